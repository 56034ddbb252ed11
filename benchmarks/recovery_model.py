"""How well the recovery check's model predicts the boat: its paths against the simulated heron.

From a steady surge (0.5 and 1 m/s, straight on) the heron in calm water, under the NMPC, is
given each of a set of constant references for the check's horizon; the recovery check's model
(safety/recovery.py) predicts the same path from the measured pose and body velocity, with its
thrusters coupled (``RecoveryConfig.coupled``) and with independent surge and yaw limits (the
preset's). Position error after
1 s and 2 s per manoeuvre and on average, to ``benchmarks/results/recovery_model.json``.

    python -m benchmarks.recovery_model
"""

from __future__ import annotations

import os
import time
from dataclasses import replace

import numpy as np

os.environ.setdefault("MUJOCO_GL", "egl")

STARTS = (0.5, 1.0)  # m/s, straight on
MANOEUVRES = ((-0.5, 1.0), (-0.5, -0.5), (0.0, 1.0), (1.0, 1.0), (0.5, -0.5), (-0.5, 0.0), (1.0, 0.2))


def main() -> None:
    """Play every start x manoeuvre and write the errors."""
    from benchmarks.common import write_results
    from safenav import tasks
    from safenav.safety.presets import aquatic_config, set_low_level
    from safenav.safety.recovery import predict

    t0 = time.perf_counter()
    config = aquatic_config().recovery
    env = tasks.load("aquatic_drone", "monitoring", task_kwargs={"scene": "open_water", "disturbances": "calm"})
    set_low_level(env, "nmpc")
    physics = env.physics
    rows = []
    for start in STARTS:
        for manoeuvre in MANOEUVRES:
            env.reset()
            for _ in range(40):
                env.step(np.array([start, 0.0]))
            body = physics.body_velocity6()
            pose = np.array([*physics.position(), physics.heading()])
            path = []
            for _ in range(config.steps):
                env.step(np.array(manoeuvre))
                path.append(physics.position())
            path = np.array(path)
            row = {"start_surge": start, "manoeuvre": list(manoeuvre)}
            for coupled in (True, False):
                poses = predict(
                    replace(config, coupled=coupled),
                    pose,
                    np.array([body[0], body[1], body[5]]),
                    np.array([manoeuvre]),
                    np.array([manoeuvre]),
                )
                error = np.hypot(*(poses[0, 1 : config.steps + 1, :2] - path).T)
                key = "coupled" if coupled else "independent"
                row[key] = {"error_1s": float(error[9]), "error_2s": float(error[-1])}
            rows.append(row)
            print(
                f"from {start} m/s, {manoeuvre}: 2 s error coupled {row['coupled']['error_2s']:.3f} m,"
                f" independent {row['independent']['error_2s']:.3f} m"
            )
    mean = {
        key: {t: float(np.mean([r[key][t] for r in rows])) for t in ("error_1s", "error_2s")}
        for key in ("coupled", "independent")
    }
    c, i = mean["coupled"]["error_2s"], mean["independent"]["error_2s"]
    print(f"mean 2 s error: coupled {c:.3f} m, independent {i:.3f} m")
    path = write_results("recovery_model", {"rows": rows, "mean": mean, "wall_s": time.perf_counter() - t0})
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
