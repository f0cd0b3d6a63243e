"""Shared pytest setup: the `slow` marker (run by default; deselect with
`-m "not slow"`) and a default configuration."""

from __future__ import annotations

import pytest

from patagia.model.config import Config


def pytest_configure(config: pytest.Config) -> None:
    config.addinivalue_line(
        "markers", "slow: a long test, still run by default (deselect with -m 'not slow')")


@pytest.fixture
def cfg() -> Config:
    """Table 1 defaults, a fresh copy per test."""
    return Config()


@pytest.fixture(scope="session")
def other_kernels_env() -> dict[str, str]:
    """The environment of a process whose numerical kernels are those another
    CPU would pick: OpenBLAS's oldest x86-64 kernel (Prescott: SSE3, no FMA)
    instead of the one chosen for this CPU, and numpy's baseline loops instead
    of the dispatched ones (AVX2/FMA, AVX-512) this CPU has. A run that gives the
    same result under it does not hang on which machine it ran."""
    import os

    env = dict(os.environ, OPENBLAS_CORETYPE="Prescott")
    try:  # numpy's own record of what it dispatches to (private, so guarded)
        from numpy._core._multiarray_umath import __cpu_dispatch__, __cpu_features__
    except ImportError:
        __cpu_dispatch__, __cpu_features__ = [], {}
    used = [f for f in __cpu_dispatch__ if __cpu_features__.get(f)]
    if used:
        env["NPY_DISABLE_CPU_FEATURES"] = " ".join(used)
    return env
