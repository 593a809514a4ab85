"""Where a controller's simulated robot-step goes: controller, physics, sensing, the rest.

    python benchmarks/step_profile.py aac runs/bench/aac-evostick-b10000-s1 runs/bench/aac-chocolate-b10000-s1
    python benchmarks/step_profile.py homing exploration --arenas 16

Each controller (anything ``swarm-demo run --controller`` takes) drives one batch of --arenas
arenas for the mission's whole duration on seeds 1..B, in this process; the table gives
microseconds per robot-step. physics = Chipmunk's ``space.step`` (every substep), sensing = the
compiled sensor and reference-model kernel, engine = the rest of ``Engine.step`` (wheel speeds,
the pymunk.batch transfers of forces and state). Run it on an otherwise idle core
(``taskset -c 1 ...``): the columns are wall times.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from designers.base import make_policy
from irl.cli import resolve_controller
from swarm_envs import engine as engine_module
from swarm_envs.engine import Engine
from swarm_envs.mission import load_mission


class Timed:
    """A callable that adds its wrapped function's wall time to ``seconds``."""

    def __init__(self, fn):
        self.fn, self.seconds = fn, 0.0

    def __call__(self, *args, **kwargs):
        t0 = time.perf_counter()
        try:
            return self.fn(*args, **kwargs)
        finally:
            self.seconds += time.perf_counter() - t0


def profile(mission, controller: str, n_arenas: int) -> dict[str, float]:
    engine = Engine(mission, n_arenas)
    seeds = list(range(1, n_arenas + 1))
    policy = make_policy([resolve_controller(controller)] * n_arenas)
    policy.reset(mission.swarm_size, seeds)
    obs = engine.reset(seeds)
    sense = Timed(engine_module.sensors.sense)
    physics = Timed(engine.space.step)
    act, step = Timed(policy.act), Timed(engine.step)
    engine_module.sensors.sense, engine.space.step = sense, physics  # the engine looks both up per call
    try:
        while not engine.done:
            obs = step(act(obs))
    finally:
        engine_module.sensors.sense = sense.fn
    robot_steps = n_arenas * mission.swarm_size * mission.steps
    us = 1e6 / robot_steps
    return {
        "F": float(np.median(engine.scores())),
        "controller": act.seconds * us,
        "physics": physics.seconds * us,
        "sensing": sense.seconds * us,
        "engine": (step.seconds - physics.seconds - sense.seconds) * us,
        "total": (act.seconds + step.seconds) * us,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("mission")
    ap.add_argument("controllers", nargs="+")
    ap.add_argument("--arenas", type=int, default=64)
    args = ap.parse_args()
    mission = load_mission(args.mission)
    print(f"mission {mission.name}, {args.arenas} arenas x {mission.swarm_size} robots, {mission.steps} steps")
    print("microseconds per robot-step (median F of the batch)")
    cols = ("controller", "physics", "sensing", "engine", "total")
    print(f"{'controller':<34}{'F':>10}" + "".join(f"{c:>12}" for c in cols))
    for text in args.controllers:
        row = profile(mission, text, args.arenas)
        label = Path(text).name if Path(text).exists() else text  # a design directory: its name
        print(f"{label[:33]:<34}{row['F']:>10.1f}" + "".join(f"{row[c]:>12.3f}" for c in cols))


if __name__ == "__main__":
    main()
