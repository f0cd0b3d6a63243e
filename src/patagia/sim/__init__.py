"""Simulation: development (genome -> MuJoCo model and film/tail tables), the
C++ episode loop and its results, flight recordings, the Python oracle loop,
and evaluators (local threads, Ray)."""

import mujoco as _mujoco  # noqa: F401  (loads libmujoco before the C++ core links to it)
