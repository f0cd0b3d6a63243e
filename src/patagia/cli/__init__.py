"""The `patagia` command line: parsing, the commands, and errors turned into
exit codes. Nothing outside this package imports it."""

from __future__ import annotations

from .main import main

__all__ = ["main"]
