"""Engine speed: robot-steps per second (robots x control steps / wall seconds), one process.

Every row runs in a fresh subprocess on one core, all sensing and reference-model processing
included, driven by a simple exploration-like controller (straight ahead, turn on the spot while a
front proximity sensor reads > 0.1), and reports the process's peak memory.

    python benchmarks/engine.py                # the full table (about 2 minutes)
    python benchmarks/engine.py --quick        # fewer steps, for a smoke test
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import subprocess
import sys
import time

import numpy as np

ROWS = [(m, b, 20) for m in ("homing", "aac", "sac", "cfa") for b in (1, 16, 64, 256)]
ROWS += [("aac", 1, 200), ("aac", 1, 1000)]


def explore(obs: np.ndarray) -> np.ndarray:
    """Straight at full speed; turn right on the spot while something is close ahead."""
    front = obs[..., [0, 1, 6, 7]].max(-1) > 0.1
    actions = np.ones(obs.shape[:-1] + (2,))
    actions[front, 1] = -1.0
    return actions


def face_row(face: str, steps: int) -> dict:
    """Rows for the API faces, measured the same way."""
    import gymnasium

    import swarm_envs

    if face == "pettingzoo":
        env = swarm_envs.parallel_env("aac")
        obs, _ = env.reset(seed=0)
        t0 = time.perf_counter()
        for _ in range(steps):
            acts = explore(np.stack([obs[a] for a in env.agents]))
            obs, *_ = env.step(dict(zip(env.agents, acts, strict=True)))
        wall = time.perf_counter() - t0
        return {"robots": 20, "arenas": 1, "rate": 20 * steps / wall}
    env = gymnasium.make_vec("swarm_envs/AAC-v0", num_envs=64)
    obs, _ = env.reset(seed=0)
    t0 = time.perf_counter()
    for _ in range(steps):
        obs, *_ = env.step(explore(obs))
    wall = time.perf_counter() - t0
    return {"robots": 20, "arenas": 64, "rate": 64 * 20 * steps / wall}


def run_row(mission_name: str, n_arenas: int, n_robots: int, steps: int) -> dict:
    from swarm_envs.engine import Engine
    from swarm_envs.mission import load_mission

    mission = load_mission(mission_name)
    if n_robots != mission.swarm_size:
        mission = mission.scaled(n_robots)
    engine = Engine(mission, n_arenas)
    obs = engine.reset(list(range(n_arenas)))
    for _ in range(5):  # warm-up: compiled kernels loaded, caches hot
        obs = engine.step(explore(obs))
    t0 = time.perf_counter()
    for _ in range(steps):
        obs = engine.step(explore(obs))
    wall = time.perf_counter() - t0
    return {"robots": n_robots, "arenas": n_arenas, "rate": n_arenas * n_robots * steps / wall}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="fewer steps per row")
    ap.add_argument("--row", nargs=3, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.row:
        name, b, n = args.row
        steps = 60 if args.quick else max(100, min(600, 400_000 // (int(b) * int(n))))
        row = face_row(name, steps) if name in ("pettingzoo", "gym-vector") else run_row(name, int(b), int(n), steps)
        row["peak_mib"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
        print(json.dumps(row))
        return

    env = {**os.environ, "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
    rows = ROWS + [("pettingzoo", 1, 20), ("gym-vector", 64, 20)]
    print(
        f"{'mission / face':<16}{'arenas':>7}{'robots':>7}{'robot-steps/s':>15}{'180 s run (ms)':>16}{'peak MiB':>10}"
    )
    for m, b, n in rows:
        cmd = [sys.executable, __file__, "--row", m, str(b), str(n)] + (["--quick"] if args.quick else [])
        if shutil.which("taskset"):  # one core, as the targets are stated
            cmd = ["taskset", "-c", "0", *cmd]
        out = subprocess.run(cmd, capture_output=True, text=True, env=env)
        if out.returncode != 0:
            print(f"{m:<16}{b:>7}{n:>7}  failed: {out.stderr.strip().splitlines()[-1]}")
            continue
        r = json.loads(out.stdout.strip().splitlines()[-1])
        run_ms = 1800 * n / r["rate"] * 1000  # one 180 s run of one arena, at this batch's rate
        print(f"{m:<16}{b:>7}{n:>7}{r['rate']:>15,.0f}{run_ms:>16.1f}{r['peak_mib']:>10.0f}")


if __name__ == "__main__":
    main()
