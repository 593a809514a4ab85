"""Pictures of an apprenticeship run, written as PNG files (matplotlib, Agg, no pyplot state).

- :func:`plot_weights`: the learned weights as a heat map, one row per landmark block (the peers
  last), one column per rank (rank 0 = the robot nearest to the landmark);
- :func:`plot_convergence`: the margin t and the distance ||mu_E - mu|| per iteration;
- :func:`plot_positions`: the demonstrations beside the final positions the designed swarm reached;
- :func:`plot_result`: all three for an ``ApprenticeshipResult``.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import PatchCollection
from matplotlib.figure import Figure
from matplotlib.patches import Circle as CirclePatch
from matplotlib.patches import Polygon
from matplotlib.ticker import MaxNLocator

from irl.features import split_names
from swarm_envs.mission import Circle, Mission, Rectangle
from swarm_envs.observation import ROBOT_RADIUS

__all__ = ["plot_weights", "plot_convergence", "plot_positions", "draw_mission", "plot_result"]

FLOOR = "0.72"  # grey floor
PATCH_COLOURS = {"black": "0.05", "white": "1.0"}


def _figure(width: float, height: float) -> Figure:
    fig = Figure(figsize=(width, height), dpi=120, layout="constrained")
    FigureCanvasAgg(fig)  # Agg canvas: works headless and never touches pyplot's global state
    return fig


def _save(fig: Figure, path: str | Path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    return path


def plot_weights(w: np.ndarray, names: Sequence[str], path: str | Path, *, title: str = "Learned weights w") -> Path:
    """Heat map of weights w (k,) whose names are ``"<block>[<rank>]"``: rows = blocks, columns = rank."""
    w = np.asarray(w, dtype=float).ravel()
    if len(w) != len(names):
        raise ValueError(f"plot_weights: {len(w)} weights but {len(names)} names; they must agree.")
    blocks = split_names(list(names))
    width = max(len(idx) for _, idx in blocks)
    grid = np.full((len(blocks), width), np.nan)
    for r, (_, idx) in enumerate(blocks):
        grid[r, : len(idx)] = w[idx]
    lim = float(np.nanmax(np.abs(grid))) or 1.0
    fig = _figure(max(5.0, 0.32 * width + 2.5), 0.45 * len(blocks) + 1.6)
    ax = fig.add_subplot()
    im = ax.imshow(grid, cmap="RdBu_r", vmin=-lim, vmax=lim, aspect="auto", interpolation="nearest")
    ax.set_yticks(range(len(blocks)), [b for b, _ in blocks])
    ax.set_xticks(range(width))
    ax.set_xlabel("rank (0 = largest feature: the robot nearest to the landmark, or to its peer)")
    ax.set_title(title)
    fig.colorbar(im, ax=ax, label="weight")
    return _save(fig, path)


def plot_convergence(margins: np.ndarray, distances: np.ndarray, path: str | Path) -> Path:
    """t per iteration (margins[i - 1] for iteration i) and ||mu_E - mu_i|| per iteration i (from 0)."""
    margins = np.asarray(margins, dtype=float)
    distances = np.asarray(distances, dtype=float)
    fig = _figure(6.0, 3.6)
    ax = fig.add_subplot()
    ax.plot(np.arange(len(distances)), distances, "o-", label=r"$\|\mu_E - \mu_i\|$", color="C0")
    if len(margins):
        ax.plot(np.arange(1, len(margins) + 1), margins, "s--", label="margin $t_i$", color="C3")
    if len(distances):
        best = int(np.argmin(distances))
        ax.plot([best], [distances[best]], "*", ms=14, color="gold", mec="k", label=f"closest (iteration {best})")
    ax.set_xlabel("iteration")
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax.set_ylabel("feature distance")
    ax.grid(alpha=0.3)
    ax.legend()
    return _save(fig, path)


def draw_mission(ax, mission: Mission) -> None:
    """Draw the arena (grey floor, outline), the patches in their colours and the obstacles on ``ax``."""
    ax.add_patch(Polygon(mission.arena.vertices(), closed=True, fc=FLOOR, ec="k", lw=2, zorder=0))
    for p in mission.patches:
        colour = PATCH_COLOURS.get(p.color, "0.5")
        if isinstance(p, Circle):
            patch = CirclePatch(p.center, p.radius, fc=colour, ec="0.3", lw=0.8, zorder=1)
        elif isinstance(p, Rectangle):
            patch = Polygon(p.corners(), closed=True, fc=colour, ec="0.3", lw=0.8, zorder=1)
        else:
            continue
        ax.add_patch(patch)
    for o in mission.obstacles:
        ax.add_patch(Polygon(o.corners(), closed=True, fc="saddlebrown", ec="k", lw=0.8, zorder=2))
    r = mission.arena.circumradius * 1.05
    ax.set_xlim(-r, r)
    ax.set_ylim(-r, r)
    ax.set_aspect("equal")
    ax.set_xticks([])
    ax.set_yticks([])


def _draw_robots(ax, configurations: np.ndarray) -> None:
    for c, conf in enumerate(configurations):
        circles = [CirclePatch(tuple(xy), ROBOT_RADIUS) for xy in conf]
        ax.add_collection(PatchCollection(circles, fc=f"C{c % 10}", ec="k", lw=0.4, alpha=0.85, zorder=3))


def plot_positions(
    mission: Mission,
    demos: np.ndarray,
    reached: np.ndarray,
    path: str | Path,
    *,
    title: str = "Designed swarm",
) -> Path:
    """Demonstrations (n, N, 2) on the left, final positions reached (m, N, 2) on the right, one colour each."""
    demos = np.asarray(demos, dtype=float).reshape(-1, mission.swarm_size, 2)
    reached = np.asarray(reached, dtype=float).reshape(-1, mission.swarm_size, 2)
    fig = _figure(10.0, 5.2)
    for k, (conf, label) in enumerate(
        [(demos, f"Demonstrations ({len(demos)})"), (reached, f"{title}: final positions ({len(reached)} runs)")]
    ):
        ax = fig.add_subplot(1, 2, k + 1)
        draw_mission(ax, mission)
        _draw_robots(ax, conf)
        ax.set_title(label)
    fig.suptitle(mission.name)
    return _save(fig, path)


def plot_result(result, mission: Mission, demos: np.ndarray, out_dir: str | Path) -> list[Path]:
    """Write weights.png, convergence.png and positions.png for an ApprenticeshipResult into out_dir."""
    out_dir = Path(out_dir)
    paths = []
    w = result.w if result.w is not None else result.last_w
    if w is not None:
        paths.append(
            plot_weights(
                w,
                result.feature_names,
                out_dir / "weights.png",
                title=f"{mission.name}: weights of iteration {result.chosen}",
            )
        )
    paths.append(plot_convergence(result.margins, result.distances, out_dir / "convergence.png"))
    paths.append(
        plot_positions(
            mission,
            demos,
            result.final_positions[result.chosen],
            out_dir / "positions.png",
            title=f"iteration {result.chosen}",
        )
    )
    return paths
