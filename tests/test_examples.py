"""Every example runs as it stands (with short runs where it takes arguments), as CleanRL smoke-tests its scripts."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

EXAMPLES = Path(__file__).parents[1] / "examples"


@pytest.mark.parametrize(
    "script, args",
    [
        ("pettingzoo_loop.py", ["aac", "5"]),
        ("gymnasium_make_vec.py", ["4", "5"]),
        ("render_video.py", ["{tmp}/run.gif", "--duration", "3"]),
        ("feature_map_positions.py", []),
    ],
)
def test_example_runs(script, args, tmp_path):
    args = [a.replace("{tmp}", str(tmp_path)) for a in args]
    out = subprocess.run([sys.executable, str(EXAMPLES / script), *args], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.strip()


@pytest.mark.slow
def test_apprenticeship_example_runs():
    out = subprocess.run(
        [sys.executable, str(EXAMPLES / "apprenticeship_own_features.py")], capture_output=True, text=True, timeout=900
    )
    assert out.returncode == 0, out.stderr[-2000:]
    assert "chosen controller" in out.stdout
