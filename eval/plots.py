"""Top-down plots: the scene's obstacles, the episode's start and goal, the path, collisions.

Figures are plain ``matplotlib.figure.Figure`` objects written straight to PNG: no pyplot, so
importing this module never changes the backend of a user's notebook or GUI session.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
from matplotlib import colormaps
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.patches import Circle, FancyBboxPatch, Rectangle
from matplotlib.transforms import Affine2D

from safenav.eval.rollout import Trajectory
from safenav.tasks.geometry import Footprints
from safenav.tasks.scene import Scene


def _subplots(nrows: int = 1, ncols: int = 1, figsize=(6, 6), squeeze: bool = True):
    """A new Figure and its axes, outside pyplot (nothing global is touched)."""
    fig = Figure(figsize=figsize)
    return fig, fig.subplots(nrows, ncols, squeeze=squeeze)


def draw_footprints(ax: Axes, footprints: Footprints, color: str = "0.35") -> None:
    """Draw obstacle footprints (rounded rectangles) on ``ax``."""
    for c, axis, half, r in zip(footprints.centres, footprints.axes, footprints.half, footprints.radius, strict=True):
        if half[0] == 0 and half[1] == 0:
            ax.add_patch(Circle(c, r, color=color))
            continue
        angle = np.arctan2(axis[1], axis[0])
        if r > 0:
            patch = FancyBboxPatch(-half, *(2 * half), boxstyle=f"round,pad={r}", color=color)
        else:
            patch = Rectangle(-half, *(2 * half), color=color)
        patch.set_transform(Affine2D().rotate(angle).translate(*c) + ax.transData)
        ax.add_patch(patch)


def plot_suite_paths(scene: Scene, records: list[dict], path: Path | str, title: str) -> Path:
    """Paths of a suite's stored records over the scene map (nominal layout): collisions as red
    crosses, the ends of stuck episodes as orange rings."""
    fig, ax = _subplots(figsize=(6, 6))
    draw_footprints(ax, scene.footprints)
    for r in records:
        pts = np.asarray(r["path"])
        color = "tab:green" if r["success"] else "tab:blue"
        ax.plot(pts[:, 0], pts[:, 1], color=color, lw=0.6, alpha=0.6)
        ax.plot(*r["goal"][:2], "+", color="0.3", ms=4)
        if r["collision_points"]:
            hits = np.asarray(r["collision_points"])
            ax.plot(hits[:, 0], hits[:, 1], "x", color="red", ms=3)
        if r.get("stuck"):  # where the robot ended up going nowhere
            ax.plot(*pts[-1], "o", mfc="none", color="tab:orange", ms=5)
    _frame(ax, scene, title)
    return _save(fig, path)


def plot_rates(rows: list[dict], path: Path | str) -> Path:
    """Success and episode-collision rates per method and suite, error bars = std across seeds."""
    suites = list(dict.fromkeys(r["suite"] for r in rows))
    fig, axes = _subplots(1, len(suites), figsize=(4.5 * len(suites), 3.6), squeeze=False)
    for ax, suite in zip(axes[0], suites, strict=True):
        rs = [r for r in rows if r["suite"] == suite]
        x = np.arange(len(rs))
        series = (("success", "success", "tab:green"), ("episode_collision", "collision (episodes)", "tab:red"))
        for shift, (key, label, color) in zip((-0.2, 0.2), series, strict=True):
            means = [100 * r[f"{key}_mean"] for r in rs]
            stds = [100 * r[f"{key}_std"] for r in rs]
            ax.bar(x + shift, means, 0.4, yerr=stds, label=label, color=color, capsize=3)
        ax.set_xticks(x, [r["method"] for r in rs], rotation=15)
        ax.set_ylim(0, 105)
        ax.set_ylabel("%")
        ax.set_title(suite, fontsize=9)
    axes[0][0].legend(fontsize=8)
    return _save(fig, path)


def plot_clearance(records: list[dict], path: Path | str, title: str) -> Path:
    """Histogram of each episode's minimum clearance, one series per method."""
    fig, ax = _subplots(figsize=(6, 3.6))
    methods = list(dict.fromkeys(r["method"] for r in records))
    for method in methods:
        # an episode that never ran (recorded as failed) has no clearance
        values = [r["min_clearance"] for r in records if r["method"] == method and r.get("min_clearance") is not None]
        ax.hist(values, bins=30, alpha=0.6, label=method)
    ax.axvline(0.0, color="red", lw=1)
    ax.set_xlabel("minimum clearance in the episode (m)")
    ax.set_ylabel("episodes")
    ax.set_title(title, fontsize=9)
    ax.legend(fontsize=8)
    return _save(fig, path)


def _frame(ax: Axes, scene: Scene, title: str) -> None:
    lo, hi = scene.bounds.low, scene.bounds.high
    ax.set_xlim(lo[0] - 0.1, hi[0] + 0.1)
    ax.set_ylim(lo[1] - 0.1, hi[1] + 0.1)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(title, fontsize=9)


def _save(fig, path: Path | str) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110, bbox_inches="tight")
    return path


def plot_trajectories(
    scene: Scene,
    trajectories: Sequence[Trajectory],
    path: Path | str,
    goal_radius: float = 0.2,
    title: str | None = None,
) -> Path:
    """Write a PNG of ``trajectories`` over the scene map (layout of the first episode)."""
    fig, ax = _subplots(figsize=(6, 6))
    layout = trajectories[0].spec.layout if trajectories else scene.nominal_layout
    draw_footprints(ax, scene.footprints_for(np.asarray(layout)))
    for region in scene.start_regions:
        ax.add_patch(Rectangle(region.low, *(2 * region.half), fill=False, ls=":", ec="tab:green", lw=0.8))
    for region in scene.goal_regions:
        ax.add_patch(Rectangle(region.low, *(2 * region.half), fill=False, ls=":", ec="tab:red", lw=0.8))
    colors = colormaps["viridis"](np.linspace(0, 0.9, max(len(trajectories), 1)))
    for traj, color in zip(trajectories, colors, strict=False):
        pos = np.asarray(traj.positions)
        ax.plot(pos[:, 0], pos[:, 1], color=color, lw=1.2)
        x, y, yaw = traj.spec.start
        ax.plot([x], [y], "o", color=color, ms=5)
        ax.arrow(x, y, 0.2 * np.cos(yaw), 0.2 * np.sin(yaw), color=color, width=0.01)
        ax.add_patch(Circle(traj.spec.goal, goal_radius, fill=False, ec=color, lw=1.5))
        hits = np.flatnonzero(traj.collisions) + 1  # positions[k+1] follows step k
        if len(hits):
            ax.plot(pos[hits, 0], pos[hits, 1], "x", color="red", ms=4)
    _frame(ax, scene, title or f"{scene.name}: {len(trajectories)} episode(s), red x = collision step")
    return _save(fig, path)


def plot_unsafe_areas(
    scene: Scene,
    box_low: np.ndarray,
    box_high: np.ndarray,
    areas: np.ndarray,
    pairs_xy: np.ndarray,
    path: Path | str,
    title: str,
    x_index: int,
    y_index: int,
) -> Path:
    """Enumeration results on the map: unsafe pairs (dots), unsafe boxes' positions (red, denser
    where they pile up), and the areas the filter gets (circles)."""
    fig, ax = _subplots(figsize=(6, 6))
    draw_footprints(ax, scene.footprints)
    if len(pairs_xy):
        step = max(1, len(pairs_xy) // 3000)
        ax.plot(pairs_xy[::step, 0], pairs_xy[::step, 1], ".", color="0.55", ms=1.5, label="unsafe pairs (training)")
    alpha = float(np.clip(3.0 / max(len(box_low), 1), 0.02, 0.3))
    for lo, hi in zip(box_low, box_high, strict=True):
        x0, y0, x1, y1 = lo[x_index], lo[y_index], hi[x_index], hi[y_index]
        ax.add_patch(Rectangle((x0, y0), x1 - x0, y1 - y0, color="tab:red", alpha=alpha, lw=0))
    for cx, cy, r in np.asarray(areas).reshape(-1, 3):
        ax.add_patch(Circle((cx, cy), r, fill=False, ec="darkred", lw=1.5))
    if len(pairs_xy):
        ax.legend(loc="upper right", fontsize=7)
    _frame(ax, scene, title)
    return _save(fig, path)
