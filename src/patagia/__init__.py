"""patagia: evolve physically simulated flying creatures (Shim & Kim) in MuJoCo."""

from __future__ import annotations

import mujoco as _mujoco  # noqa: F401  (loads libmujoco before the C++ core links to it)

__version__ = "0.1.0"
