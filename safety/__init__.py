"""The online safety layer: the CBF-QP filter, the escape supervisor, the backup check, the NMPC."""

from safenav.safety.backup_check import BackupCheck, BackupConfig
from safenav.safety.cbf_qp import CBFQP, QPSolution
from safenav.safety.deadlock_escape import EscapeConfig, EscapeSupervisor
from safenav.safety.filter import CBFSafetyFilter, FilterConfig
from safenav.safety.layer import LAYERS, LayerConfig, SafetyLayer
from safenav.safety.presets import aquatic_config, filter_for, make_safe_env, turtlebot3_config
from safenav.safety.wrappers import SafeEnvironment, SafetyFilterWrapper

__all__ = [
    "CBFQP",
    "LAYERS",
    "BackupCheck",
    "BackupConfig",
    "CBFSafetyFilter",
    "EscapeConfig",
    "EscapeSupervisor",
    "FilterConfig",
    "LayerConfig",
    "QPSolution",
    "SafeEnvironment",
    "SafetyFilterWrapper",
    "SafetyLayer",
    "aquatic_config",
    "filter_for",
    "make_safe_env",
    "turtlebot3_config",
]
