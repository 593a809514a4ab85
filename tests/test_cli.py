"""The command line end to end: missions, run, render, design (with F and from demonstrations), resume."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from irl.cli import main, parse_seeds
from swarm_envs.mission import MISSIONS_DIR


def short_mission(tmp_path: Path, name: str = "homing", seconds: float = 5.0) -> str:
    """A copy of a shipped mission with short runs (same name, so shipped demonstrations fit)."""
    text = (MISSIONS_DIR / f"{name}.toml").read_text().replace("duration = 180.0", f"duration = {seconds}")
    path = tmp_path / f"{name}_short.toml"
    path.write_text(text)
    return str(path)


def test_missions_lists_the_four(capsys):
    assert main(["missions"]) == 0
    out = capsys.readouterr().out
    assert [line.split()[0] for line in out.strip().splitlines()] == ["aac", "cfa", "homing", "sac"]


def test_run_json(capsys, tmp_path):
    assert main(["run", short_mission(tmp_path, "aac"), "--controller", "exploration", "--seeds", "1-3", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["seeds"] == [1, 2, 3] and len(data["scores"]) == 3 and data["mission"] == "aac"
    assert {"mission", "controller", "seeds", "scores", "mean", "median"} <= set(data)


def test_run_is_deterministic_and_prints_table(capsys, tmp_path):
    m = short_mission(tmp_path, "aac")
    main(["run", m, "--controller", "--nstates 1 --s0 2", "--seeds", "4,9", "--json"])
    first = json.loads(capsys.readouterr().out)["scores"]
    main(["run", m, "--controller", "--nstates 1 --s0 2", "--seeds", "4,9", "--json"])
    assert json.loads(capsys.readouterr().out)["scores"] == first
    main(["run", m, "--controller", "exploration", "--seeds", "1-2"])
    out = capsys.readouterr().out
    assert "median F" in out and "seed      2" in out


@pytest.mark.parametrize(
    "argv, message",
    [
        (["run", "aacc", "--controller", "exploration"], "Did you mean 'aac'"),
        (["run", "aac", "--controller", "--nstates 1 --s0 7"], "--s0 7"),
        (["run", "aac", "--controller", "no_such.json"], "neither an AutoMoDe string"),
        (["run", "aac", "--controller", "exploration", "--seeds", "x-y"], "--seeds must look like"),
        (["render", "aac", "--controller", "exploration", "--out", "a.jpg"], "must end in .png"),
    ],
)
def test_bad_input_gets_one_clear_error(argv, message, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err


@pytest.mark.parametrize(
    "argv, message",
    [
        (["run", "aac", "--controller", "exploration", "--workers", "0"], "--workers: must be >= 1"),
        (["design", "aac", "--budget", "-3", "--out", "x"], "--budget: must be >= 1"),
        (["design", "aac", "--demos", "--iterations", "two", "--out", "x"], "--iterations: must be a whole number"),
    ],
)
def test_bad_counts_fail_at_the_command_line(argv, message, capsys):
    with pytest.raises(SystemExit) as exit_:
        main(argv)
    assert exit_.value.code == 2 and message in capsys.readouterr().err


def test_parse_seeds():
    assert parse_seeds("1-3") == [1, 2, 3] and parse_seeds("5") == [5] and parse_seeds("1,4-5") == [1, 4, 5]


def test_render_png_and_gif(tmp_path, capsys):
    m = short_mission(tmp_path, "aac", 3)
    assert main(["render", m, "--controller", "exploration", "--out", str(tmp_path / "end.png"), "--size", "96"]) == 0
    assert main(["render", m, "--controller", "exploration", "--out", str(tmp_path / "run.gif"), "--size", "96"]) == 0
    assert (tmp_path / "end.png").stat().st_size > 0 and (tmp_path / "run.gif").stat().st_size > 0


def _design(tmp_path, *extra: str) -> int:
    return main(["design", short_mission(tmp_path), "--seed", "3", "--eval-seeds", "2", "--workers", "1", *extra])


def test_design_chocolate_then_run_and_render_it(tmp_path, capsys):
    out = tmp_path / "choc"
    assert _design(tmp_path, "--designer", "chocolate", "--budget", "432", "--out", str(out)) == 0
    for f in ("controller.json", "controller.txt", "scores.json", "history.jsonl", "fresh_scores.json"):
        assert (out / f).exists(), f
    assert (out / "controller.txt").read_text().startswith("--nstates")
    assert main(["run", short_mission(tmp_path), "--controller", str(out), "--seeds", "1-2"]) == 0
    text = (out / "controller.txt").read_text().strip()
    assert main(["run", short_mission(tmp_path), "--controller", text, "--seeds", "1"]) == 0
    # a non-empty --out without --resume is refused, naming both ways out
    assert _design(tmp_path, "--designer", "chocolate", "--budget", "432", "--out", str(out)) == 2
    assert "--resume" in capsys.readouterr().err


@pytest.mark.parametrize("designer, budget", [("chocolate", 864), ("evostick", 3000)])
def test_design_resumes_after_kill_as_if_never_stopped(tmp_path, designer, budget):
    """Interrupt a design once its first iteration is saved; --resume ends exactly as an uninterrupted run."""
    mission = short_mission(tmp_path)
    common = [
        "design",
        mission,
        "--designer",
        designer,
        "--budget",
        str(budget),
        "--seed",
        "2",
        "--eval-seeds",
        "2",
        "--workers",
        "1",
    ]
    full = tmp_path / "full"
    assert main([*common, "--out", str(full)]) == 0
    cut = tmp_path / "cut"
    proc = subprocess.Popen(
        [sys.executable, "-m", "irl.cli", *common, "--out", str(cut)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    deadline = time.time() + 120
    while time.time() < deadline and not (cut / "history.jsonl").exists():
        time.sleep(0.02)
    proc.send_signal(signal.SIGINT)
    assert proc.wait(timeout=60) == 130  # the CLI's exit code for an interruption
    assert not (cut / "scores.json").exists(), "the interruption should land before the design finished"
    assert main([*common, "--out", str(cut), "--resume"]) == 0
    assert json.loads((cut / "controller.json").read_text()) == json.loads((full / "controller.json").read_text())
    assert (cut / "history.jsonl").read_text() == (full / "history.jsonl").read_text()


def test_design_from_shipped_demonstrations_and_resume(tmp_path, capsys):
    out = tmp_path / "demo"
    args = ["--demos", "--designer", "chocolate", "--iterations", "1", "--budget", "432", "--out", str(out)]
    assert _design(tmp_path, *args) == 0
    for f in ("weights.png", "convergence.png", "positions.png", "controller.json", "fresh_scores.json"):
        assert (out / f).exists(), f
    first = (out / "history.jsonl").read_text().strip().splitlines()
    # resume with more iterations continues after the saved ones
    args[args.index("--iterations") + 1] = "2"
    assert _design(tmp_path, *args, "--resume") == 0
    again = (out / "history.jsonl").read_text().strip().splitlines()
    assert again[: len(first)] == first and len(again) == len(first) + 1
    assert "chosen controller" in capsys.readouterr().out


def test_demonstrations_for_another_mission_are_refused(tmp_path, capsys):
    demos = Path(__file__).parents[1] / "irl" / "demos" / "aac.toml"
    code = _design(
        tmp_path, "--demos", str(demos), "--budget", "432", "--iterations", "1", "--out", str(tmp_path / "x")
    )
    assert code == 2 and "aac" in capsys.readouterr().err
