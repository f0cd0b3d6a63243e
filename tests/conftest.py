"""Shared pytest setup: the `slow` marker (run by default; deselect with
`-m "not slow"`) and a default configuration."""

from __future__ import annotations

import pytest

from patagia.config import Config


def pytest_configure(config: pytest.Config) -> None:
    config.addinivalue_line(
        "markers", "slow: a long test, still run by default (deselect with -m 'not slow')")


@pytest.fixture
def cfg() -> Config:
    """Table 1 defaults, a fresh copy per test."""
    return Config()
