"""Surface-vessel hydrodynamics in MuJoCo's process-global ``mjcb_passive`` callback.

The forces are computed by a compiled C function (``tasks/_hydro.c``) installed through ctypes,
so MuJoCo calls it without the GIL; :func:`forces_numpy` is the same physics in numpy, the
reference the tests compare against. The callback acts only on models carrying a numeric named
``safenav_hydro`` (see :class:`HydroParams` for its layout), so it leaves every other model in
the process untouched, and chains to a callback installed before it.

There is no Python fallback on purpose: with any Python callable installed as
``mjcb_passive``, MuJoCo 4.0.1's bindings fail to compile every model ("engine error: Python
exception raised"), so a Python callback cannot stand in for ours while tasks are built.
"""

from __future__ import annotations

import ctypes
import math
import threading
from dataclasses import dataclass

import mujoco
import numpy as np

PACKED_NAME = "safenav_hydro"
VERSION = 1
# indices into the packed vector (kept in step with the enum in tasks/_hydro.c)
P_VERSION, P_BODY, P_RHO, P_CB, P_WATER = 0, 1, 2, 3, 4
P_CF, P_AREA, P_LIN = 5, 11, 17
P_NHULL, P_RADIUS, P_LENGTH, P_NSAMPLE = 23, 24, 25, 26
P_CURRENT = 27  # cx, cy, field amplitude, field wavelength, field phase
P_HULLS = 32


@dataclass(frozen=True)
class HydroParams:
    """Hydrodynamic parameters of one vessel (SI units), as stored in its MJCF ``<custom>``."""

    rho: float = 1000.0
    buoyancy: float = 1.0  # C_b
    drag: tuple[float, ...] = (0.93, 1.0, 1.0, 1.0, 1.0, 0.9)  # C_Fx C_Fy C_Fz C_Mx C_My C_Mz
    area: tuple[float, ...] = (0.05, 0.27, 0.65, 0.02, 0.05, 0.02)  # A_x A_y A_z I_x I_y I_z
    linear: tuple[float, ...] = (0.0, 0.0, 200.0, 30.0, 30.0, 0.0)
    hull_radius: float = 0.12
    hull_length: float = 1.35
    samples: int = 8
    hull_centres: tuple[tuple[float, float, float], ...] = ((0.0, 0.39, 0.0), (0.0, -0.39, 0.0))
    water_level: float = 0.0
    current: tuple[float, float, float, float, float] = (0.0, 0.0, 0.0, 0.0, 0.0)

    def pack(self, body_id: int = -1) -> list[float]:
        """The ``safenav_hydro`` vector the callback reads."""
        v = [float(VERSION), float(body_id), self.rho, self.buoyancy, self.water_level]
        v += list(self.drag) + list(self.area) + list(self.linear)
        v += [float(len(self.hull_centres)), self.hull_radius, self.hull_length, float(self.samples)]
        v += list(self.current)
        for c in self.hull_centres:
            v += list(c)
        return v

    @classmethod
    def from_spec_numerics(cls, numerics: dict[str, list[float]]) -> HydroParams:
        """Read the ``hydro_*`` numerics of a vessel MJCF (names without prefix)."""
        hulls = numerics["hydro_hulls"]
        centres = np.asarray(numerics["hydro_hull_centres"], dtype=float).reshape(-1, 3)
        if len(centres) != int(hulls[0]):
            raise ValueError(f"hydro_hulls says {int(hulls[0])} hulls, hydro_hull_centres has {len(centres)}")
        return cls(
            rho=float(numerics["hydro_rho"][0]),
            buoyancy=float(numerics["hydro_buoyancy"][0]),
            drag=tuple(map(float, numerics["hydro_drag"])),
            area=tuple(map(float, numerics["hydro_area"])),
            linear=tuple(map(float, numerics["hydro_linear"])),
            hull_radius=float(hulls[1]),
            hull_length=float(hulls[2]),
            samples=int(hulls[3]),
            hull_centres=tuple(tuple(map(float, c)) for c in centres),
            current=tuple(map(float, numerics.get("hydro_current", (0.0,) * 5))),
        )

    @classmethod
    def from_model(cls, model: mujoco.MjModel) -> HydroParams:
        """The parameters packed into a compiled model."""
        v = params_vector(model)
        if v is None:
            raise ValueError(f"model has no '{PACKED_NAME}' numeric")
        n = int(v[P_NHULL])
        return cls(
            rho=v[P_RHO],
            buoyancy=v[P_CB],
            drag=tuple(v[P_CF : P_CF + 6]),
            area=tuple(v[P_AREA : P_AREA + 6]),
            linear=tuple(v[P_LIN : P_LIN + 6]),
            hull_radius=v[P_RADIUS],
            hull_length=v[P_LENGTH],
            samples=int(v[P_NSAMPLE]),
            hull_centres=tuple(tuple(v[P_HULLS + 3 * i : P_HULLS + 3 * i + 3]) for i in range(n)),
            water_level=v[P_WATER],
            current=tuple(v[P_CURRENT : P_CURRENT + 5]),
        )


def params_vector(model: mujoco.MjModel) -> np.ndarray | None:
    """A writable view of the model's packed parameters, or None if it carries none."""
    for i in range(model.nnumeric):
        if model.numeric(i).name.endswith(PACKED_NAME):
            adr, size = model.numeric_adr[i], model.numeric_size[i]
            return model.numeric_data[adr : adr + size]
    return None


def set_current(model: mujoco.MjModel, cx: float, cy: float, amplitude=0.0, wavelength=0.0, phase=0.0) -> None:
    """Set the water current: uniform ``(cx, cy)`` plus a cellular field of ``amplitude``."""
    v = params_vector(model)
    v[P_CURRENT : P_CURRENT + 5] = (cx, cy, amplitude, wavelength, phase)


def current_at(v: np.ndarray, x: float, y: float) -> tuple[float, float]:
    """Water current (m/s) at world ``(x, y)`` for packed parameters ``v``."""
    cx, cy, amp, lam, ph = v[P_CURRENT : P_CURRENT + 5]
    if amp != 0 and lam > 0:
        k = 2 * math.pi / lam
        return cx + amp * math.sin(k * y + ph), cy + amp * math.cos(k * x + ph)
    return cx, cy


def submerged_area(radius: float, depth: float) -> float:
    """Submerged area of a circle of ``radius`` whose centre is ``depth`` below the water line."""
    if depth >= radius:
        return math.pi * radius**2
    if depth <= -radius:
        return 0.0
    return radius**2 * (math.pi - math.acos(depth / radius)) + depth * math.sqrt(radius**2 - depth**2)


def forces_numpy(model: mujoco.MjModel, data: mujoco.MjData, v: np.ndarray) -> np.ndarray:
    """The generalized forces (nv,) the callback adds for packed parameters ``v`` (reference)."""
    qfrc = np.zeros(model.nv)
    body = int(v[P_BODY])
    pos, rot = data.xpos[body].copy(), data.xmat[body].reshape(3, 3)
    dof = model.jnt_dofadr[model.body_jntadr[body]]
    vel = data.qvel[dof : dof + 6]
    rho, g = v[P_RHO], -model.opt.gravity[2]
    cx, cy = current_at(v, pos[0], pos[1])
    vb = rot.T @ (vel[:3] - np.array([cx, cy, 0.0]))
    cf, area, lin = v[P_CF : P_CF + 6], v[P_AREA : P_AREA + 6], v[P_LIN : P_LIN + 6]
    f_body = -(0.5 * rho * cf[:3] * area[:3] * vb * np.abs(vb) + lin[:3] * vb)
    w = vel[3:]
    torque_body = -(0.5 * rho * cf[3:] * area[3:] * w * np.abs(w) + lin[3:] * w)
    force, torque = np.zeros(3), np.zeros(3)
    # drag acts at the body origin: translational dofs get the world force, rotational the torque
    mujoco.mj_applyFT(model, data, rot @ f_body, rot @ torque_body, pos, body, qfrc)
    radius, length, n = v[P_RADIUS], v[P_LENGTH], int(v[P_NSAMPLE])
    for h in range(int(v[P_NHULL])):
        centre = v[P_HULLS + 3 * h : P_HULLS + 3 * h + 3]
        for s in range(n):
            local = centre + np.array([length * ((s + 0.5) / n - 0.5), 0.0, 0.0])
            point = pos + rot @ local
            f = rho * g * v[P_CB] * submerged_area(radius, v[P_WATER] - point[2]) * (length / n)
            force[:] = (0.0, 0.0, f)
            mujoco.mj_applyFT(model, data, force, torque, point, body, qfrc)
    return qfrc


# --- installing the callback -------------------------------------------------------------------
_lock = threading.Lock()
_installed = None  # the object we handed to mujoco.set_mjcb_passive
_previous = None  # what was installed before us
_lib = None


def _library():
    global _lib
    if _lib is None:
        from safenav.tasks import _hydro

        if _hydro.header_version() != mujoco.mj_version():
            raise RuntimeError(
                f"safenav's compiled hydrodynamics were built against MuJoCo headers {_hydro.header_version()}, "
                f"but MuJoCo {mujoco.mj_version()} is installed: install the MuJoCo pyproject.toml names "
                "('pip install -e .'), or rebuild against the installed one with "
                "'pip install --no-build-isolation --force-reinstall --no-deps -e .'"
            )
        lib = ctypes.CDLL(_hydro.__file__)
        lib.safenav_set_previous.argtypes = [ctypes.c_void_p]
        lib.safenav_hydro_passive.argtypes = [ctypes.c_void_p, ctypes.c_void_p]
        lib.safenav_hydro_passive.restype = None
        _lib = lib
    return _lib


def install() -> None:
    """Install the hydrodynamics callback in this process, chaining to the one before (idempotent).

    A C callback installed before (a ctypes function) is called from C; a Python one through a
    Python wrapper (slow, and MuJoCo then cannot compile models: see the module docstring).
    """
    global _installed, _previous
    with _lock:
        current = mujoco.get_mjcb_passive()
        if _installed is not None and current is _installed:
            return
        lib = _library()
        _previous = current
        if current is None or isinstance(current, ctypes._CFuncPtr):
            lib.safenav_set_previous(ctypes.cast(current, ctypes.c_void_p) if current is not None else None)
            _installed = lib.safenav_hydro_passive
        else:

            def chained(m, d, _prev=current, _fn=lib.safenav_hydro_passive):
                _prev(m, d)
                _fn(m._address, d._address)

            lib.safenav_set_previous(None)
            _installed = chained
        mujoco.set_mjcb_passive(_installed)


def uninstall() -> None:
    """Remove the callback, restoring whatever was installed before it."""
    global _installed, _previous
    with _lock:
        if _installed is not None and mujoco.get_mjcb_passive() is _installed:
            mujoco.set_mjcb_passive(_previous)
            if _lib:
                _lib.safenav_set_previous(None)
        _installed, _previous = None, None


def installed() -> bool:
    """Whether our callback is the one MuJoCo calls now."""
    return _installed is not None and mujoco.get_mjcb_passive() is _installed
