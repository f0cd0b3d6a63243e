"""The one base class of every user-facing input error: the CLI prints its
one-line message and exits 2."""

from __future__ import annotations


class InputError(ValueError):
    """Bad input from the user: a file, a value, a flag (one clear line)."""
