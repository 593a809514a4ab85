"""``swarm-demo``: one command line over the whole project.

    swarm-demo missions
    swarm-demo run MISSION --controller C --seeds 1-10 [--json]
    swarm-demo render MISSION --controller C --seed S --out FILE.png|.gif|.mp4
    swarm-demo design MISSION --designer chocolate --budget 10000 --seed 1 --out DIR [--resume]
    swarm-demo design MISSION --demos [FILE] --designer chocolate --iterations 50 --budget 10000 --out DIR

MISSION is a shipped mission's name or the path of a mission file. C is an AutoMoDe string, a
controller JSON file, a design directory, or a built-in example (``swarm-demo run --help``).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np

from swarm_envs.errors import DesignError, SwarmError

DESIGNERS = ("chocolate", "evostick", "ppo")


def positive_int(text: str) -> int:
    """argparse type: an int >= 1, so bad counts fail at the command line with a clear message."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a whole number >= 1, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {value}")
    return value


def parse_seeds(text: str) -> list[int]:
    """``"1-10"``, ``"3"`` or ``"1,4,9"`` -> a list of seeds."""
    seeds: list[int] = []
    try:
        for part in text.split(","):
            if "-" in part.strip()[1:]:
                lo, hi = part.split("-", 1)
                seeds.extend(range(int(lo), int(hi) + 1))
            else:
                seeds.append(int(part))
    except ValueError:
        raise SwarmError(f"--seeds must look like 1-10, 7 or 1,4,9; got {text!r}.") from None
    if not seeds:
        raise SwarmError(f"--seeds {text!r} gives no seed.")
    return seeds


def resolve_controller(text: str):
    """A controller spec from a built-in example name, an AutoMoDe string or a saved file."""
    from designers.automode import EXAMPLES, parse_pfsm
    from designers.base import load_controller
    from designers.network import Network

    if text in EXAMPLES:
        return parse_pfsm(EXAMPLES[text])
    if text == "zero-network":
        return Network.zeros()
    return load_controller(text)


def _controller_label(text: str) -> str:
    return text if len(text) < 80 else text[:77] + "..."


def cmd_missions(args: argparse.Namespace) -> None:
    from swarm_envs.mission import load_mission, shipped_missions

    for name in shipped_missions():
        print(f"{name:<8} {load_mission(name).description}")


def cmd_run(args: argparse.Namespace) -> None:
    from designers.evaluator import Evaluator
    from swarm_envs.mission import load_mission

    mission = load_mission(args.mission)
    spec = resolve_controller(args.controller)
    seeds = parse_seeds(args.seeds)
    with Evaluator(mission, workers=args.workers) as ev:
        scores = ev.run([spec] * len(seeds), seeds).mission_scores
    if args.json:
        print(
            json.dumps(
                {
                    "mission": mission.name,
                    "controller": args.controller,
                    "seeds": seeds,
                    "scores": [float(s) for s in scores],
                    "mean": float(np.mean(scores)),
                    "median": float(np.median(scores)),
                }
            )
        )
        return
    print(f"mission {mission.name}, controller {_controller_label(args.controller)}")
    for s, f in zip(seeds, scores, strict=True):
        print(f"  seed {s:>6}  F = {f:10.2f}")
    print(f"  mean F = {np.mean(scores):.2f}   median F = {np.median(scores):.2f}   over {len(seeds)} seeds")


def cmd_render(args: argparse.Namespace) -> None:
    from designers.base import make_policy
    from swarm_envs.engine import Engine
    from swarm_envs.mission import load_mission
    from swarm_envs.render import render_frame, write_png, write_video

    mission = load_mission(args.mission)
    spec = resolve_controller(args.controller)
    out = Path(args.out)
    video = out.suffix.lower() in (".gif", ".mp4")
    if not video and out.suffix.lower() != ".png":
        raise SwarmError(f"--out must end in .png (final state), .gif or .mp4 (the whole run); got {out.name!r}.")
    engine = Engine(mission, 1)
    policy = make_policy([spec])
    policy.reset(mission.swarm_size, [args.seed])
    obs = engine.reset([args.seed])
    frames = [render_frame(engine, size=args.size)] if video else []
    while not engine.done:
        obs = engine.step(policy.act(obs))
        if video and engine.t % args.every == 0:
            frames.append(render_frame(engine, size=args.size))
    out.parent.mkdir(parents=True, exist_ok=True)
    if video:
        write_video(frames, out, fps=10 / args.every * args.speed)
    else:
        write_png(render_frame(engine, size=args.size), out)
    print(f"wrote {out} (F = {engine.scores()[0]:.2f})")


def _designer(name: str):
    if name == "chocolate":
        from designers.chocolate import design
    elif name == "evostick":
        from designers.evostick import design
    elif name == "ppo":
        from designers.ppo import design
    else:  # argparse's choices make this unreachable
        raise DesignError(f"unknown designer {name!r}; choose one of {DESIGNERS}.")
    return design


def cmd_design(args: argparse.Namespace) -> None:
    from designers.base import MissionObjective
    from designers.evaluator import Evaluator
    from swarm_envs.mission import load_mission

    mission = load_mission(args.mission)
    design = _designer(args.designer)
    out = Path(args.out)
    if out.exists() and any(out.iterdir()) and not args.resume:
        raise DesignError(
            f"--out {out} exists and is not empty. Pass --resume to continue the design saved there, "
            "or choose a new directory."
        )
    with Evaluator(mission, workers=args.workers) as ev:
        if args.demos is None:
            result = design(mission, MissionObjective(), args.budget, args.seed, ev, out_dir=out, resume=args.resume)
            print(f"designed controller (score {result.score:.2f}) written to {out / 'controller.json'}")
            _report_fresh(mission, result.controller, ev, out, args.eval_seeds)
            return
        _design_from_demos(args, mission, design, ev, out)


def _design_from_demos(args: argparse.Namespace, mission: Any, design: Any, ev: Any, out: Path) -> None:
    """Demo-Cho: apprenticeship learning around ``design``, from the demonstrations alone."""
    import irl
    from irl.apprenticeship import ApprenticeshipConfig
    from irl.plots import plot_result

    path = irl.shipped_demonstrations(mission.name) if args.demos == "" else Path(args.demos)
    demos = irl.load_demonstrations(path, mission)
    config = ApprenticeshipConfig(iterations=args.iterations, budget=args.budget, solver=args.solver)
    result = irl.learn(
        mission,
        demos,
        irl.landmark_features(mission),
        design,
        ev,
        seed=args.seed,
        out_dir=out,
        resume=args.resume,
        config=config,
    )
    pictures = plot_result(result, mission, demos, out)
    print(f"chosen controller: iteration {result.chosen}, ||mu_E - mu|| = {result.distances[result.chosen]:.4f}")
    _report_fresh(mission, result.controller, ev, out, args.eval_seeds)
    print("pictures: " + ", ".join(str(p) for p in pictures))


def _report_fresh(mission: Any, spec: Any, ev: Any, out: Path, n: int) -> None:
    """F of the designed controller over fresh seeds, never used while designing; saves both."""
    from designers.base import save_controller
    from designers.evaluator import FRESH_SEEDS_START

    seeds = list(range(FRESH_SEEDS_START, FRESH_SEEDS_START + n))
    scores = ev.run([spec] * n, seeds).mission_scores
    summary = {"mission": mission.name, "seeds": seeds, "scores": scores.tolist(), "median": float(np.median(scores))}
    (out / "fresh_scores.json").write_text(json.dumps(summary, indent=2) + "\n")
    save_controller(spec, out / "controller.json")
    print(f"F over {n} fresh seeds: median {np.median(scores):.2f}, mean {np.mean(scores):.2f}")


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="swarm-demo", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    sub = ap.add_subparsers(dest="command", required=True, metavar="COMMAND")

    p = sub.add_parser("missions", help="list the shipped missions")
    p.set_defaults(func=cmd_missions)

    controller_help = (
        "an AutoMoDe string ('--nstates 1 --s0 0 --rwm0 50'), a controller .json, a design directory, "
        "or a built-in: exploration, explore-then-stop, attract-then-stop, phototaxis-explore, four-states, "
        "zero-network"
    )
    p = sub.add_parser("run", help="run a controller over several seeds and print F")
    p.add_argument("mission", help="a shipped mission's name or a mission file")
    p.add_argument("--controller", required=True, help=controller_help)
    p.add_argument("--seeds", default="1-10", help="e.g. 1-10, 7 or 1,4,9 (default 1-10)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--workers", type=positive_int, default=1, help="processes (default 1)")
    p.set_defaults(func=cmd_run)

    p = sub.add_parser("render", help="picture (PNG) or video (GIF/MP4) of one run")
    p.add_argument("mission")
    p.add_argument("--controller", required=True, help=controller_help)
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--out", required=True, help="FILE.png (final state), FILE.gif or FILE.mp4 (whole run)")
    p.add_argument("--size", type=positive_int, default=480, help="frame width and height in pixels")
    p.add_argument("--every", type=positive_int, default=5, help="video: keep one control step in EVERY (default 5)")
    p.add_argument("--speed", type=float, default=4.0, help="video: times real time (default 4)")
    p.set_defaults(func=cmd_render)

    p = sub.add_parser("design", help="design a controller with the mission's F, or from demonstrations")
    p.add_argument("mission")
    p.add_argument("--designer", choices=DESIGNERS, default="chocolate")
    p.add_argument("--budget", type=positive_int, default=10000, help="simulation runs per design (default 10000)")
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--out", required=True, help="directory for the controller, scores and history")
    p.add_argument("--resume", action="store_true", help="continue the design saved in --out")
    p.add_argument("--workers", type=positive_int, default=None, help="processes (default: every core)")
    p.add_argument("--eval-seeds", type=positive_int, default=20, help="fresh seeds to report F on (default 20)")
    p.add_argument(
        "--demos",
        nargs="?",
        const="",
        default=None,
        help="learn from demonstrations instead of F: a demonstrations file, or none for the shipped ones",
    )
    p.add_argument("--iterations", type=positive_int, default=50, help="apprenticeship iterations (default 50)")
    p.add_argument("--solver", choices=("svm", "projection", "max_margin"), default="svm")
    p.set_defaults(func=cmd_design)
    return ap


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        args.func(args)
    except SwarmError as e:
        print(f"swarm-demo: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("\nswarm-demo: interrupted; what was saved can be continued with --resume.", file=sys.stderr)
        return 130
    return 0


if __name__ == "__main__":
    sys.exit(main())
