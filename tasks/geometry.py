"""Planar geometry: obstacle footprints as rounded rectangles, their distance field, angles."""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from safenav.tasks import _hotpath

_VERTICAL_TOL = 1e-6
_SPHERE = int(mujoco.mjtGeom.mjGEOM_SPHERE)
_ROUND = (int(mujoco.mjtGeom.mjGEOM_CYLINDER), int(mujoco.mjtGeom.mjGEOM_CAPSULE))
_BOX = int(mujoco.mjtGeom.mjGEOM_BOX)


def wrap_angle(angle: np.ndarray | float) -> np.ndarray | float:
    """Wrap an angle (a float or an array of them) to [-pi, pi)."""
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


def yaw_from_quat(quat: np.ndarray) -> float:
    """Heading (rotation about world z) of a unit quaternion ``[w, x, y, z]``."""
    w, x, y, z = quat.tolist() if isinstance(quat, np.ndarray) else quat
    return float(np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z)))


@dataclass(frozen=True)
class Footprints:
    """Obstacle footprints on the floor plane, each a rectangle with rounded corners.

    A footprint is ``{q : |R^T (q - centre)| <= half}`` grown by ``radius``: a box is a
    rectangle with radius 0, a vertical cylinder is a point with its radius. ``axes[i]`` holds
    the footprint's local x axis ``(cos yaw, sin yaw)``.
    """

    centres: np.ndarray  # (k, 2)
    axes: np.ndarray  # (k, 2)
    half: np.ndarray  # (k, 2)
    radius: np.ndarray  # (k,)
    geom_ids: np.ndarray  # (k,) geom ids in the model they came from

    def __len__(self) -> int:
        return len(self.radius)

    def shifted(self, index: np.ndarray, offsets: np.ndarray) -> Footprints:
        """A copy with ``centres[index] += offsets``."""
        centres = self.centres.copy()
        np.add.at(centres, index, offsets)
        return Footprints(centres, self.axes, self.half, self.radius, self.geom_ids)

    def __post_init__(self):
        # one row per footprint, the layout tasks/_hotpath.c reads
        packed = np.column_stack([self.centres, self.axes, self.half, self.radius]).astype(np.float64)
        object.__setattr__(self, "_packed", np.ascontiguousarray(packed.reshape(-1, 7)))

    def distance_to(self, x: float, y: float) -> float:
        """Signed distance from the point ``(x, y)`` to the nearest footprint (compiled hot path)."""
        return _hotpath.footprint_distance(x, y, self._packed)

    def rectangle_distance_to(self, x: float, y: float, yaw: float, hx: float, hy: float) -> float:
        """Signed distance from the rectangle centred at ``(x, y)``, heading ``yaw``, half-extents
        ``(hx, hy)`` to the nearest footprint (compiled hot path; < 0: overlapping, by the least
        depth along an edge normal)."""
        return _hotpath.footprint_rect_distance(x, y, yaw, hx, hy, self._packed)

    def rectangle_distance(self, x: float, y: float, yaw: float, hx: float, hy: float) -> float:
        """:meth:`rectangle_distance_to` in numpy (the reference the hot path is tested against)."""
        ours = _Rectangle(np.array((x, y)), np.array((math.cos(yaw), math.sin(yaw))), np.array((hx, hy)))
        best = math.inf
        for centre, axis, half, radius in zip(self.centres, self.axes, self.half, self.radius, strict=True):
            theirs = _Rectangle(np.asarray(centre, float), np.asarray(axis, float), np.asarray(half, float))
            normals = (*ours.normals(), *theirs.normals())
            gap = theirs.centre - ours.centre
            # the separating axis test on the four edge normals
            separation = max(abs(gap @ n) - ours.reach(n) - theirs.reach(n) for n in normals)
            if separation > 0.0:  # apart: the nearest points include a corner of one of them
                separation = min(ours.distance(theirs.corners()).min(), theirs.distance(ours.corners()).min())
            best = min(best, float(separation) - float(radius))
        return best

    def distance(self, points: np.ndarray) -> np.ndarray:
        """Signed distance from each of ``points`` (n, 2) to the nearest footprint (n,)."""
        points = np.atleast_2d(points)
        if len(self) == 0:
            return np.full(len(points), np.inf)
        d = points[:, None, :] - self.centres[None, :, :]
        cx, sx = self.axes[:, 0], self.axes[:, 1]
        qx = np.abs(d[..., 0] * cx + d[..., 1] * sx) - self.half[:, 0]
        qy = np.abs(d[..., 1] * cx - d[..., 0] * sx) - self.half[:, 1]
        outside = np.hypot(np.maximum(qx, 0.0), np.maximum(qy, 0.0))
        inside = np.minimum(np.maximum(qx, qy), 0.0)
        return np.min(outside + inside - self.radius, axis=1)


@dataclass(frozen=True)
class _Rectangle:
    """A rectangle: centre, unit x axis, half-extents (the numpy reference's geometry)."""

    centre: np.ndarray
    axis: np.ndarray
    half: np.ndarray

    def normals(self) -> tuple[np.ndarray, np.ndarray]:
        """Its two edge normals."""
        return self.axis, np.array((-self.axis[1], self.axis[0]))

    def reach(self, n: np.ndarray) -> float:
        """Half its extent along the unit vector ``n``."""
        u, v = self.normals()
        return float(self.half[0] * abs(u @ n) + self.half[1] * abs(v @ n))

    def corners(self) -> np.ndarray:
        """Its four corners (4, 2)."""
        u, v = self.normals()
        signs = np.array([(-1, -1), (-1, 1), (1, -1), (1, 1)], dtype=float)
        return self.centre + (signs * self.half) @ np.stack([u, v])

    def distance(self, points: np.ndarray) -> np.ndarray:
        """Distance from each of ``points`` (n, 2) to it (0 inside)."""
        u, v = self.normals()
        rel = points - self.centre
        qx, qy = np.abs(rel @ u) - self.half[0], np.abs(rel @ v) - self.half[1]
        return np.hypot(np.maximum(qx, 0.0), np.maximum(qy, 0.0))


def footprints_from_model(model: mujoco.MjModel, data: mujoco.MjData, geom_ids: np.ndarray) -> Footprints:
    """Footprints of ``geom_ids`` at their current pose (``data`` after kinematics).

    Boxes and vertical cylinders/capsules/spheres are exact; any other geom (mesh, ellipsoid,
    tilted cylinder) is replaced by its bounding box, which over-approximates it.
    """
    geom_ids = np.asarray(geom_ids, dtype=int)
    k = len(geom_ids)
    centres = np.zeros((k, 2))
    axes = np.zeros((k, 2))
    half = np.zeros((k, 2))
    radius = np.zeros(k)
    for i, g in enumerate(geom_ids):
        xmat = data.geom_xmat[g].reshape(3, 3)
        gtype = int(model.geom_type[g])
        size = model.geom_size[g]
        vertical = abs(abs(xmat[2, 2]) - 1.0) < _VERTICAL_TOL
        centres[i] = data.geom_xpos[g, :2]
        if gtype == _SPHERE or (vertical and gtype in _ROUND):
            axes[i] = (1.0, 0.0)
            radius[i] = size[0]
        elif gtype == _BOX and vertical:
            axes[i] = xmat[:2, 0] / np.linalg.norm(xmat[:2, 0])
            half[i] = size[:2]
        else:
            # bounding box in the world frame, from the geom-frame AABB
            aabb_centre, aabb_half = model.geom_aabb[g, :3], model.geom_aabb[g, 3:]
            centres[i] = data.geom_xpos[g, :2] + (xmat @ aabb_centre)[:2]
            axes[i] = (1.0, 0.0)
            half[i] = (np.abs(xmat) @ aabb_half)[:2]
    return Footprints(centres, axes, half, radius, geom_ids)
