"""Only what pyproject.toml and setup.cfg cannot declare: the C extensions.

``safenav.tasks._hotpath`` holds the per-step task arithmetic (numpy references beside it).
``safenav.tasks._hydro`` is the boat's hydrodynamics callback, compiled against the MuJoCo
headers shipped in the mujoco wheel (a build requirement in pyproject.toml); it reads
mjModel/mjData fields but calls no MuJoCo function, so it does not link against libmujoco.
There is no Python fallback for it: MuJoCo's bindings cannot compile models while a Python
function is installed as ``mjcb_passive``, so ``safenav.tasks.hydrodynamics`` refuses a build
made for another MuJoCo version and says how to rebuild.
``safenav.safety._nmpc`` is the boat's NMPC solver; it includes the prediction model that
casadi generated into ``safety/_nmpc_model.c`` (committed; safety/nmpc_codegen.py rebuilds it).
``safenav.safety._cbfqp`` solves the CBF-QP exactly (safety/cbf_qp.py keeps Clarabel as fallback).
``safenav.safety._follower`` is the escape supervisor's geometry (numpy references in safety/deadlock_escape.py).
``safenav.safety._backup`` rolls out the backup check's paths (numpy reference in safety/backup_check.py).
``safenav.safety._enumeration`` draws the enumeration's samples and runs the policy on them (the
torch network in safety/enumeration.py is the reference); -O3 for its vector loops.
"""

import os

import mujoco
from setuptools import Extension, setup

MUJOCO_INCLUDE = os.path.join(os.path.dirname(mujoco.__file__), "include")

setup(
    ext_modules=[
        Extension("safenav.tasks._hotpath", ["tasks/_hotpath.c"], extra_compile_args=["-O2"]),
        Extension(
            "safenav.safety._nmpc",
            ["safety/_nmpc.c"],
            depends=["safety/_nmpc_model.c"],
            extra_compile_args=["-O2"],
        ),
        Extension(
            "safenav.tasks._hydro", ["tasks/_hydro.c"], include_dirs=[MUJOCO_INCLUDE], extra_compile_args=["-O2"]
        ),
        Extension("safenav.safety._cbfqp", ["safety/_cbfqp.c"], extra_compile_args=["-O2"]),
        Extension("safenav.safety._follower", ["safety/_follower.c"], extra_compile_args=["-O2"]),
        Extension("safenav.safety._backup", ["safety/_backup.c"], extra_compile_args=["-O2"]),
        Extension("safenav.safety._enumeration", ["safety/_enumeration.c"], extra_compile_args=["-O3"]),
    ]
)
