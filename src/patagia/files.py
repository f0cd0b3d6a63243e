"""Writing files so that a crash leaves the old file or the new one, never a
mix, and never through a link planted where the temporary file goes.

Every file patagia writes (run folders, brains, recordings, figures, videos)
goes through `atomic_open` (or `atomic_path`, for writers that open files by
name): the content goes to a fresh temporary file next to the target (NAME.tmp;
any file or link already there is removed first, and the new one is created
with O_EXCL | O_NOFOLLOW, so it is never an existing file or a link's target),
is flushed to disk, then renamed over the target. A write that fails removes
its temporary file. A bottom layer, like errors: it imports nothing of patagia."""

from __future__ import annotations

import os
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import IO, Any

TMP = ".tmp"


def temporary_path(path: str | Path, keep_suffix: bool = False) -> Path:
    """Where the content of `path` is written before it replaces it: NAME.tmp,
    or STEM.tmp.SUFFIX with `keep_suffix` (for writers that pick the format by
    the suffix, ffmpeg)."""
    p = Path(path)
    return p.with_name(f"{p.stem}{TMP}{p.suffix}" if keep_suffix else p.name + TMP)


def _create_fresh(tmp: Path) -> int:
    """A new, empty file at `tmp`, opened for writing; whatever was there (a
    stale temporary file, a planted link) is removed, never written through."""
    tmp.unlink(missing_ok=True)
    flags = os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW | os.O_CLOEXEC
    return os.open(tmp, flags, 0o666)


def fsync_dir(folder: str | Path) -> None:
    """Flush a folder's entries (a rename in it) to disk, where the system allows."""
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def _replace(tmp: Path, path: Path, keep_previous: Path | None) -> None:
    if keep_previous is not None and path.exists():
        os.replace(path, keep_previous)
    os.replace(tmp, path)
    fsync_dir(path.parent)


@contextmanager
def atomic_open(path: str | Path, mode: str = "w", keep_previous: str | Path | None = None,
                keep_suffix: bool = False) -> Iterator[IO[Any]]:
    """A file object ("w": text, UTF-8; "wb": bytes) whose content replaces
    `path` when the block ends without an error (and is thrown away when it
    does not). `keep_previous`: the file it replaces is first moved there (a
    checkpoint's previous one)."""
    if mode not in ("w", "wb"):
        raise ValueError(f"atomic_open: mode {mode!r}, expected 'w' or 'wb'")
    p = Path(path)
    tmp = temporary_path(p, keep_suffix)
    fd = _create_fresh(tmp)
    try:
        with os.fdopen(fd, mode, **({"encoding": "utf-8"} if mode == "w" else {})) as f:
            yield f
            f.flush()
            os.fsync(f.fileno())
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    _replace(tmp, p, None if keep_previous is None else Path(keep_previous))


@contextmanager
def atomic_path(path: str | Path, keep_suffix: bool = False) -> Iterator[Path]:
    """The name of a fresh, empty temporary file for a writer that opens files
    by name (ffmpeg); what it wrote there replaces `path` when the block ends
    without an error."""
    p = Path(path)
    tmp = temporary_path(p, keep_suffix)
    os.close(_create_fresh(tmp))
    try:
        yield tmp
        fd = os.open(tmp, os.O_RDONLY | os.O_NOFOLLOW)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    _replace(tmp, p, None)


def write_atomic(path: str | Path, data: str | bytes,
                 keep_previous: str | Path | None = None) -> None:
    """Write `data` (text as UTF-8, or bytes) to `path` through `atomic_open`."""
    with atomic_open(path, "wb" if isinstance(data, bytes) else "w", keep_previous) as f:
        f.write(data)
