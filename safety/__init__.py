"""The online safety layer: CBF-QP filter (cvxpy + Clarabel), filter wrappers, NMPC."""

from safenav.safety.cbf_qp import CBFQP, QPSolution
from safenav.safety.filter import CBFSafetyFilter, FilterConfig
from safenav.safety.presets import aquatic_config, filter_for, make_safe_env, turtlebot3_config
from safenav.safety.wrappers import SafeEnvironment, SafetyFilterWrapper

__all__ = [
    "CBFQP",
    "CBFSafetyFilter",
    "FilterConfig",
    "QPSolution",
    "SafeEnvironment",
    "SafetyFilterWrapper",
    "aquatic_config",
    "filter_for",
    "make_safe_env",
    "turtlebot3_config",
]
