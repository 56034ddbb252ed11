"""Two policies written for this check, in no way tuned to the safety layer: each drives at its
goal the way a careless learned policy might. Both read only the observation dict.

* ``corner_cutter``: full speed at the goal, its heading biased 0.35 rad to port, so that it
  cuts every corner on one side and grazes what stands there;
* ``weaver``: goal-directed, its heading weaving ±0.6 rad with the distance travelled toward
  the goal (a policy whose turns do not settle).
"""

from __future__ import annotations

import math

import numpy as np

# (max forward speed m/s, max yaw rate rad/s) by the odometry's length: 3 the TurtleBot3, 6 the boat
LIMITS = {3: (0.22, 2.84), 6: (1.5, 1.0)}


def _steer(observation, offset: float) -> np.ndarray:
    speed, turn = LIMITS[len(observation["odometry"])]
    distance, bearing = float(observation["goal"][0]), float(observation["goal"][1])
    error = math.atan2(math.sin(bearing + offset), math.cos(bearing + offset))
    v = speed * max(0.0, math.cos(error)) * min(1.0, distance / 0.5)
    return np.array([v, max(-turn, min(turn, 2.0 * error))])


def corner_cutter(observation) -> np.ndarray:
    """At the goal at full speed, heading 0.35 rad to port of it."""
    return _steer(observation, 0.35)


def weaver(observation) -> np.ndarray:
    """At the goal, the heading weaving with the distance still to go."""
    return _steer(observation, 0.6 * math.sin(3.0 * float(observation["goal"][0])))
