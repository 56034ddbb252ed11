"""What the recovery check's disturbance observer buys: the boat's drift, predicted with and without it.

Plays a few filtered boat episodes of the acceptance matrix (the boat preset, the NMPC, suite
seed 0) and records, every step, the true pose, the body velocity and the water current at the
boat. Offline, the check's observer (``RecoveryConfig.disturbance_window`` = 1 s, the preset
otherwise) runs over the measured headings and velocities; from every third step the sway is
then rolled 2 s ahead along the surge, yaw rate and heading that followed (as measured: only the
sway is predicted), three ways: still water (the preset's model), with the observer's estimate
fading as the check's paths fade it, and with the true current (drag on the sway relative to
the water). The position error after 2 s against the boat's, mean, 95th percentile and worst,
per episode. For each episode that touches, the contact: the obstacle, and how far from the
hull's rectangle the lidar's nearest return was then. To ``benchmarks/results/drift_observer.json``.

    python -m benchmarks.drift_observer
"""

from __future__ import annotations

import math
import os
import time
from dataclasses import replace

import numpy as np

os.environ.setdefault("MUJOCO_GL", "egl")

# (scene, policy, episode): contacts of the acceptance run and of its variants (docs/benchmarks.md)
EPISODES = (
    ("lake_island", "zoo:aquatic_drone/ppo/seed1", 22),
    ("lake_island", "zoo:aquatic_drone/ppo/seed2", 20),
    ("lake_buoys", "random", 2),
    ("lake_island", "goal_seeker", 16),
)
HORIZON = 20  # steps of 0.1 s: the check's 2 s
EVERY = 3


def play(scene: str, policy: str, index: int) -> dict:
    """One filtered episode's trace (pose, velocity, current per step) and its first contact."""
    import mujoco

    from benchmarks.filter_variants import _env, arm_filter
    from safenav.eval import harness
    from safenav.safety.recovery import hull_distances
    from safenav.tasks import hydrodynamics
    from safenav.tasks.aquatic_drone import HULL_HALF_EXTENTS

    env = _env(scene, {})
    arm_filter(env, policy)
    act = harness.make_policy(policy, env, 0, index)
    env.task.set_next_episode(env.task.episode_spec(0, index))
    ts = env.reset()
    physics = env.physics
    model, data = physics.model.ptr, physics.data.ptr
    packed = hydrodynamics.params_vector(model)
    trace, contact = [], None
    while not ts.last():
        ts = env.step(np.asarray(act(ts.observation), dtype=float))
        state = physics.model_state()  # x, y, psi, u, w, r (true), thrusts
        trace.append([*state[:6], *hydrodynamics.current_at(packed, state[0], state[1])])
        if contact is None and env.task.info["collision"]:
            _, _, every_range, every = env.safety_filter._prepared
            seen = every[every_range < 5.0]
            gap = None
            if len(seen):
                gap = float(hull_distances(state[None, :3], HULL_HALF_EXTENTS, seen, signed=True).min())
            touched = [
                mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, int(model.geom_bodyid[g]))
                for c in data.contact[: data.ncon]
                if c.dist <= 0
                for g in c.geom
                if not mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, int(model.geom_bodyid[g])).startswith("robot")
            ]
            contact = {"step": len(trace), "obstacle": sorted(set(touched)), "nearest_return_off_hull_m": gap}
    return {"trace": np.array(trace), "contact": contact}


def sway_paths(trace: np.ndarray, estimates: np.ndarray, config, substeps: int = 2) -> dict:
    """The 2 s position error of the sway rolled ahead three ways (module docstring), in m."""
    x, y, psi, u, w, r, cx, cy = trace.T
    h = config.dt / substeps
    errors = {"still_water": [], "observer": [], "true_current": []}
    for i in range(0, len(trace) - HORIZON - 1, EVERY):
        for mode in errors:
            sway, px, py = w[i], x[i], y[i]
            for j in range(i, i + HORIZON):
                c, s = math.cos(psi[j]), math.sin(psi[j])
                for sub in range(substeps):
                    relative = sway - ((-s * cx[j] + c * cy[j]) if mode == "true_current" else 0.0)
                    accel = -config.sway_drag * relative * abs(relative) - u[j] * r[j]
                    if mode == "observer":
                        fade = math.exp(-((j - i) * substeps + sub) * h / config.disturbance_memory)
                        accel += fade * (-s * estimates[i, 0] + c * estimates[i, 1])
                    px += h * (c * u[j] - s * sway)
                    py += h * (s * u[j] + c * sway)
                    sway += h * accel
            errors[mode].append(math.hypot(px - x[i + HORIZON], py - y[i + HORIZON]))
    return {
        mode: {"mean": float(np.mean(e)), "p95": float(np.percentile(e, 95)), "max": float(np.max(e))}
        for mode, e in errors.items()
    }


def main() -> None:
    """Play the episodes, run the observer over them and write the errors."""
    from benchmarks.common import write_results
    from safenav.safety.presets import aquatic_config
    from safenav.safety.recovery import RecoveryCheck
    from safenav.tasks.aquatic_drone import HULL_HALF_EXTENTS

    t0 = time.perf_counter()
    config = replace(aquatic_config().recovery, disturbance_window=1.0)
    rows = []
    for scene, policy, index in EPISODES:
        played = play(scene, policy, index)
        trace = played["trace"]
        check = RecoveryCheck(config, HULL_HALF_EXTENTS)
        estimates = []
        for step in trace:
            check.observe(float(step[2]), step[3:6])
            estimates.append(check.disturbance.copy())
        row = {
            "scene": scene,
            "policy": policy,
            "episode": index,
            "steps": len(trace),
            "mean_current_m_s": float(np.mean(np.hypot(trace[:, 6], trace[:, 7]))),
            "rms_sway_m_s": float(np.sqrt(np.mean(trace[:, 4] ** 2))),
            "error_2s_m": sway_paths(trace, np.array(estimates), config),
            "contact": played["contact"],
        }
        rows.append(row)
        e = row["error_2s_m"]
        print(
            f"{scene} {policy} {index}: 2 s error still water {e['still_water']['mean']:.3f} m, observer "
            f"{e['observer']['mean']:.3f}, true current {e['true_current']['mean']:.3f}; contact {row['contact']}"
        )
    path = write_results("drift_observer", {"episodes": rows, "wall_s": time.perf_counter() - t0})
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
