"""A planar lidar as MuJoCo rangefinders: ``sectors`` cones over 360 deg, ``rays`` rays each.

Sector ``i`` is centred on bearing ``i * 360/sectors`` deg (sector 0 straight ahead, counting
anticlockwise) and its rays are spread evenly inside it. The task reads them once per control
step: no-hit (-1) becomes the max range, readings are clipped to [range_min, range_max], and
Gaussian noise comes from the task's own seeded generator (MuJoCo's ``noise`` attribute only
stores a number).
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from safenav.tasks import _hotpath
from safenav.tasks.checks import InputError, number

NUMERIC_NAME = "safenav_lidar"  # [sectors, rays, range_min, range_max, noise_std] in the model
RAY_PREFIX = "lidar_ray_"


@dataclass(frozen=True)
class LidarConfig:
    """Sector layout, range limits (m) and noise of the planar lidar."""

    sectors: int = 15
    rays: int = 4
    range_min: float = 0.12
    range_max: float = 3.5
    noise_std: float = 0.01

    def __post_init__(self):
        number("lidar sectors", self.sectors, low=1, high=360, integer=True)
        number("lidar rays", self.rays, low=1, high=64, integer=True)
        number("lidar range_min", self.range_min, low=0.0)
        number("lidar range_max", self.range_max, low=0.0, low_open=True)
        if self.range_min >= self.range_max:
            raise InputError(f"lidar range_min ({self.range_min}) must be below range_max ({self.range_max})")
        number("lidar noise_std", self.noise_std, low=0.0)

    def bearings(self) -> np.ndarray:
        """Bearing of every ray in the robot frame (rad), shape (sectors, rays)."""
        width = 2.0 * np.pi / self.sectors
        centres = np.arange(self.sectors) * width
        offsets = ((np.arange(self.rays) + 0.5) / self.rays - 0.5) * width
        return centres[:, None] + offsets[None, :]

    def sector_bearings(self) -> np.ndarray:
        """Bearing of every sector's centre (rad), shape (sectors,)."""
        return np.arange(self.sectors) * (2.0 * np.pi / self.sectors)

    def as_numeric(self) -> list[float]:
        """The values stored in the model's ``safenav_lidar`` numeric."""
        return [self.sectors, self.rays, self.range_min, self.range_max, self.noise_std]

    @classmethod
    def from_model(cls, model: mujoco.MjModel) -> LidarConfig:
        """The configuration a compiled model was built with."""
        data = model.numeric(NUMERIC_NAME).data
        return cls(int(data[0]), int(data[1]), float(data[2]), float(data[3]), float(data[4]))


def add_lidar(body: mujoco.MjsBody, mount: mujoco.MjsSite, spec: mujoco.MjSpec, config: LidarConfig) -> None:
    """Add one site and one rangefinder per ray to ``spec``, at ``mount`` on ``body``."""
    quat = np.zeros(4)
    for s, row in enumerate(config.bearings()):
        for r, bearing in enumerate(row):
            # rangefinders look along the site's +z: tilt z onto x, then turn by the bearing
            mujoco.mju_euler2Quat(quat, [0.0, np.pi / 2, bearing], "XYZ")
            name = f"{RAY_PREFIX}{s}_{r}"
            body.add_site(name=name, pos=mount.pos, quat=quat, size=[0.002] * 3, group=5)
            sensor = spec.add_sensor(
                name=name, type=mujoco.mjtSensor.mjSENS_RANGEFINDER, objtype=mujoco.mjtObj.mjOBJ_SITE, objname=name
            )
            sensor.intprm[0] = 1 << int(mujoco.mjtRayDataField.mjRAYDATA_DIST)


def reduce_rays(
    raw: np.ndarray, config: LidarConfig, noise: np.ndarray | None, rays_out: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Per-sector (mean, min) of raw rangefinder readings (sectors*rays,), with optional noise.

    ``rays_out`` (float64, sectors*rays), if given, receives every ray's processed reading.
    """
    mean = np.empty(config.sectors)
    low = np.empty(config.sectors)
    _hotpath.lidar_reduce(raw, noise, config.rays, config.range_min, config.range_max, mean, low, rays_out)
    return mean, low


def process_rays_numpy(raw: np.ndarray, config: LidarConfig, noise: np.ndarray | None) -> np.ndarray:
    """Every ray's reading as :func:`reduce_rays` processes it, in numpy (for tests)."""
    ranges = np.where(raw < 0.0, config.range_max, raw)
    if noise is not None:
        ranges = ranges + noise
    return np.clip(ranges, config.range_min, config.range_max)


def reduce_rays_numpy(raw: np.ndarray, config: LidarConfig, noise: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
    """Reference implementation of :func:`reduce_rays` in numpy (for tests)."""
    ranges = process_rays_numpy(raw, config, noise).reshape(config.sectors, config.rays)
    return ranges.mean(axis=1), ranges.min(axis=1)
