"""Only what setup.cfg cannot declare: the task's two small C extensions.

``tasks._hydro`` is compiled against the MuJoCo headers shipped in the mujoco wheel (a build
requirement in pyproject.toml); it reads mjModel/mjData fields but calls no MuJoCo function,
so it does not link against libmujoco. tasks/hydrodynamics.py checks at import that the
headers match the installed MuJoCo and falls back to a Python callback if they do not.
"""

import os

import mujoco
from setuptools import Extension, setup

MUJOCO_INCLUDE = os.path.join(os.path.dirname(mujoco.__file__), "include")

setup(
    ext_modules=[
        Extension("tasks._hotpath", ["tasks/_hotpath.c"], extra_compile_args=["-O2"]),
        Extension("tasks._hydro", ["tasks/_hydro.c"], include_dirs=[MUJOCO_INCLUDE], extra_compile_args=["-O2"]),
    ]
)
