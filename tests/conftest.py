"""Shared pytest setup: the `slow` marker (run by default; deselect with
`-m "not slow"`), the `gl` marker and the `chromium` fixture of the tests that
need what only Debian packages give (offscreen OpenGL, a headless browser:
./scripts/test.sh installs them as root; elsewhere those tests skip, saying
what is missing), and a default configuration."""

from __future__ import annotations

import shutil

import pytest

from patagia.model.config import Config

_gl_missing: str | None = None  # "" once offscreen OpenGL was found to work


def pytest_configure(config: pytest.Config) -> None:
    config.addinivalue_line(
        "markers", "slow: a long test, still run by default (deselect with -m 'not slow')")
    config.addinivalue_line(
        "markers", "gl: renders with offscreen OpenGL (EGL or OSMesa); skipped, naming the "
                   "Debian package to install, where none works")


def gl_missing() -> str:
    """'' when offscreen OpenGL works here, else the one line `patagia render`
    would print (viz/render.py's probe of EGL, then OSMesa; asked once)."""
    global _gl_missing
    if _gl_missing is None:
        from patagia.viz.render import RenderError, choose_gl_backend

        try:
            choose_gl_backend()
            _gl_missing = ""
        except RenderError as e:
            _gl_missing = str(e)
    return _gl_missing


@pytest.hookimpl(tryfirst=True)
def pytest_runtest_setup(item: pytest.Item) -> None:
    if item.get_closest_marker("gl") is not None and gl_missing():
        pytest.skip(gl_missing())


@pytest.fixture(scope="session")
def chromium() -> str:
    """The headless browser the viewer test drives: Debian's chromium."""
    for name in ("chromium", "chromium-browser"):
        found = shutil.which(name)
        if found:
            return found
    pytest.skip("no chromium on PATH: the viewer's browser test needs Debian's chromium "
                "(./scripts/test.sh installs it when run as root)")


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
