"""Writing files so that a crash leaves the old file or the new one, never a
mix, and never through a link planted where the temporary file goes.

Every file patagia writes (run folders, brains, recordings, figures, videos)
goes through `atomic_open` (or `atomic_path`, for writers that open files by
name): the content goes to a fresh temporary file next to the target (NAME.tmp;
any file or link already there is removed first, and the new one is created
with O_EXCL | O_NOFOLLOW, so it is never an existing file or a link's target),
is flushed to disk, then renamed over the target. A write that fails removes
its temporary file.

Every JSON or TOML file patagia reads (genomes, brains, paths, configs, run
folders' files) goes through `read_json`/`parse_json` or `read_toml`/
`parse_toml`: a file over a size limit, nesting past a depth limit, or a number
past the digit and float limits is refused with one line naming the file, as
the caller's InputError kind (docs/model.md, "Input limits"). A bottom layer,
like errors: it imports nothing of patagia."""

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
    """`tmp` renamed over `path`; with `keep_previous`, the file it replaces goes
    there first, by a second name (a hard link, or a copy where the system has
    none) renamed over it, so that `path` is never missing: a reader, or a kill,
    between the two renames finds the old file or the new one."""
    if keep_previous is not None and path.exists():
        second = temporary_path(keep_previous)
        second.unlink(missing_ok=True)
        try:
            os.link(path, second, follow_symlinks=False)
        except OSError:
            with open(path, "rb") as src, os.fdopen(_create_fresh(second), "wb") as dst:
                dst.write(src.read())
        os.replace(second, keep_previous)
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


# ------------------------------------------------------------------ reading
# Limits on every file patagia reads (docs/model.md, "Input limits"): a file a
# person or patagia writes is far inside them; one past them is refused with one
# line before a parser overflows, recurses or takes the machine's memory.
MAX_BYTES = 64 * 2**20  # a checkpoint of a 10^4-brain population is a few MB
MAX_DEPTH = 32  # the deepest of patagia's documents nests 5 levels
MAX_NUMBER_CHARS = 100  # repr() of a float is at most 24 characters
MAX_INT_DIGITS = 300  # past 10^308 an integer is no float; rng states are 39 digits


class _Refused(Exception):
    """What a JSON or TOML number hook found wrong (turned into the caller's error)."""


def read_text(path: str | Path, what: str, error: type[Exception],
              max_bytes: int = MAX_BYTES) -> str:
    """The UTF-8 text of the file `path` (a `what`, e.g. "genome"); `error`
    (the caller's InputError kind) with one line when it cannot be read, is not
    a file, is over `max_bytes` or is not UTF-8."""
    p = Path(path)
    try:
        with open(p, "rb") as f:
            data = f.read(max_bytes + 1)
    except IsADirectoryError:
        raise error(f"cannot read {what} {p}: it is a folder") from None
    except OSError as e:
        raise error(f"cannot read {what} {p}: {e.strerror or e}") from None
    if len(data) > max_bytes:
        raise error(f"{what} {p} is over the {max_bytes // 2**20} MiB limit") from None
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError:
        raise error(f"{what} {p} is not UTF-8 text") from None


def nesting_depth(text: str) -> int:
    """How deep brackets and braces nest in JSON or TOML `text`, strings left out."""
    import re
    from itertools import accumulate

    bare = re.sub(r'"(?:[^"\\\n]|\\.)*"|\'[^\'\n]*\'', "", text)
    marks = re.sub(r"[^\[\]{}]+", "", bare)
    return max(accumulate(1 if c in "[{" else -1 for c in marks), default=0)


def _json_int(s: str) -> int:
    if len(s.lstrip("-")) > MAX_INT_DIGITS:
        raise _Refused(f"an integer of {len(s.lstrip('-'))} digits (at most {MAX_INT_DIGITS})")
    return int(s)


def _json_float(s: str) -> float:
    if len(s) > MAX_NUMBER_CHARS:
        raise _Refused(f"a number of {len(s)} characters (at most {MAX_NUMBER_CHARS})")
    v = float(s)
    if v in (float("inf"), float("-inf")):
        raise _Refused(f"the number {s}, beyond the float range")
    return v


def parse_json(text: str, where: str, error: type[Exception],
               max_depth: int = MAX_DEPTH, invalid: str = "is not valid JSON") -> Any:
    """JSON `text` (the content of `where`) parsed within the limits above;
    `error` with one line naming `where` and what is wrong (`invalid`: what
    that line says of text that is no JSON)."""
    import json

    depth = nesting_depth(text)
    if depth > max_depth:
        raise error(f"{where} nests {depth} levels deep (at most {max_depth})")
    try:
        return json.loads(text, parse_int=_json_int, parse_float=_json_float)
    except _Refused as e:
        raise error(f"{where} holds {e}") from None
    except (ValueError, RecursionError) as e:  # JSONDecodeError is a ValueError
        raise error(f"{where} {invalid}: {e}") from None


def read_json(path: str | Path, what: str, error: type[Exception],
              max_bytes: int = MAX_BYTES, max_depth: int = MAX_DEPTH) -> Any:
    """The JSON document in the file `path` (a `what`), read and parsed within
    the limits above; `error` (the caller's InputError kind) with one line."""
    return parse_json(read_text(path, what, error, max_bytes), f"{what} {Path(path)}", error,
                      max_depth)


def _check_numbers(value: Any) -> None:
    if isinstance(value, bool):
        return
    if isinstance(value, int) and abs(value) >= 10**MAX_INT_DIGITS:
        raise _Refused(f"an integer of more than {MAX_INT_DIGITS} digits")
    if isinstance(value, dict):
        for v in value.values():
            _check_numbers(v)
    elif isinstance(value, list):
        for v in value:
            _check_numbers(v)


def parse_toml(text: str, where: str, error: type[Exception],
               max_depth: int = MAX_DEPTH) -> dict[str, Any]:
    """TOML `text` (the content of `where`) parsed within the limits above."""
    import tomllib

    depth = nesting_depth(text)
    if depth > max_depth:
        raise error(f"{where} nests {depth} levels deep (at most {max_depth})")
    try:
        data = tomllib.loads(text, parse_float=_json_float)
        _check_numbers(data)
    except _Refused as e:
        raise error(f"{where} holds {e}") from None
    except (ValueError, RecursionError) as e:  # TOMLDecodeError is a ValueError
        raise error(f"{where} is not valid TOML: {e}") from None
    return data


def read_toml(path: str | Path, what: str, error: type[Exception],
              max_bytes: int = MAX_BYTES, max_depth: int = MAX_DEPTH) -> dict[str, Any]:
    """The TOML document in the file `path` (a `what`), read and parsed within
    the limits above; `error` (the caller's InputError kind) with one line."""
    return parse_toml(read_text(path, what, error, max_bytes), f"{what} {Path(path)}", error,
                      max_depth)
