"""Only what setup.cfg cannot declare: the small C extension of the task's hot path."""

from setuptools import Extension, setup

setup(ext_modules=[Extension("tasks._hotpath", ["tasks/_hotpath.c"], extra_compile_args=["-O2"])])
