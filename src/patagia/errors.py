"""The one error family of every user-facing input error. Library modules raise
a kind of `InputError` (ConfigError, GenomeError, BrainError, PathError,
RunDirError, ...); the command line (`patagia.cli.main`) alone turns it into one
line on stderr and exit code 2."""

from __future__ import annotations


class InputError(ValueError):
    """Bad input from the user: a file, a value, a flag (one clear line)."""


class UsageError(InputError):
    """A command-line argument that is not acceptable (one clear line)."""
