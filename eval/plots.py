"""Top-down plots: the scene's obstacles, the episode's start and goal, the path, collisions."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.patches import Circle, FancyBboxPatch, Rectangle  # noqa: E402
from matplotlib.transforms import Affine2D  # noqa: E402

from eval.rollout import Trajectory  # noqa: E402
from tasks.geometry import Footprints  # noqa: E402
from tasks.scene import Scene  # noqa: E402


def draw_footprints(ax: plt.Axes, footprints: Footprints, color: str = "0.35") -> None:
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


def plot_trajectories(
    scene: Scene,
    trajectories: Sequence[Trajectory],
    path: Path | str,
    goal_radius: float = 0.2,
    title: str | None = None,
) -> Path:
    """Write a PNG of ``trajectories`` over the scene map (layout of the first episode)."""
    fig, ax = plt.subplots(figsize=(6, 6))
    layout = trajectories[0].spec.layout if trajectories else scene.nominal_layout
    draw_footprints(ax, scene.footprints_for(np.asarray(layout)))
    for region in scene.start_regions:
        ax.add_patch(Rectangle(region.low, *(2 * region.half), fill=False, ls=":", ec="tab:green", lw=0.8))
    for region in scene.goal_regions:
        ax.add_patch(Rectangle(region.low, *(2 * region.half), fill=False, ls=":", ec="tab:red", lw=0.8))
    colors = plt.cm.viridis(np.linspace(0, 0.9, max(len(trajectories), 1)))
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
    lo, hi = scene.bounds.low, scene.bounds.high
    ax.set_xlim(lo[0] - 0.1, hi[0] + 0.1)
    ax.set_ylim(lo[1] - 0.1, hi[1] + 0.1)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(title or f"{scene.name}: {len(trajectories)} episode(s), red x = collision step")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120, bbox_inches="tight")
    plt.close(fig)
    return path
