"""The online safety layer: CBF-QP filter (cvxpy + Clarabel), filter wrappers, NMPC."""

from safety.cbf_qp import CBFQP, QPSolution
from safety.filter import CBFSafetyFilter, FilterConfig
from safety.presets import aquatic_config, filter_for, make_safe_env, turtlebot3_config
from safety.wrappers import SafeEnvironment, SafetyFilterWrapper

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
