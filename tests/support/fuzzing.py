"""The fuzz suite's command-line cases, shared by tests/test_fuzz.py (a few
hundred cases in CI) and experiments/fuzz_long.py (the long run): hypothesis
strategies for the CLI's numeric flags and for damaged run-folder files, each
driven through `patagia.cli.main.main` in this process. The one property: the
command ends with exit 0 or exit 2 and at most one line on stderr (a refusal
starts "patagia: "), never an exception, a traceback or a hang. Every flag
value is chosen so a case stays fast (a few tenths of a second of flight)."""

from __future__ import annotations

import contextlib
import io
import json
import math
import shutil
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from hypothesis import strategies as st

from patagia.cli.main import main
from patagia.runs import RunDir, load_checkpoint

ROOT = Path(__file__).parent.parent.parent
GLIDER = ROOT / "examples" / "glider.json"
# TEST-NET-1: never an address of this machine, so `view` fails to bind (a bind sends
# nothing) rather than serving; only loopback and this address are ever named
NO_HOST = ["--host", "192.0.2.1"]

TINY1 = ["--quiet", "--set", "ga.population=2", "--set", "ga.generations=1",
         "--set", "fitness.steps=5"]
TINY2 = ["--quiet", "--set", "stage2.population=2", "--set", "stage2.generations=1",
         "--set", "stage2.steps=5"]


class Failure(AssertionError):
    """A case that broke the property: the command, its exit code and stderr."""


def run_cli(argv: list[str]) -> tuple[int, str, str]:
    """`patagia ARGV` in this process: (exit code, stdout, stderr). An exception
    out of main is a Failure."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            code = main(argv)
        except SystemExit as e:  # noqa: PERF203 - main may still exit (argparse's --help)
            code = e.code if isinstance(e.code, int) else 1
        except BaseException as e:  # anything else is what the suite looks for
            raise Failure(f"patagia {' '.join(argv)}: {type(e).__name__}: {e}") from e
    return code, out.getvalue(), err.getvalue()


def check(argv: list[str]) -> int:
    """Run one case and check the property; its exit code."""
    code, _, err = run_cli(argv)
    lines = err.strip().splitlines()
    if code == 2 and lines and ": error: " in lines[-1] and lines[0].startswith("usage: "):
        lines = ["patagia: " + lines[-1]]  # argparse's refusal: its usage, then one line
    if code not in (0, 2) or len(lines) > 1 or "Traceback" in err or \
            (code == 2 and not (lines and lines[0].startswith("patagia: "))):
        raise Failure(f"patagia {' '.join(argv)}: exit {code}, stderr {err[-800:]!r}")
    return code


# ------------------------------------------------------------ flag values
JUNK = st.sampled_from(["", "x", "1e400", "-1e400", "0x10", "1_0", " 3", "٣", "--", "1,5"])


def ints(lo: int, hi: int, far: bool = False) -> st.SearchStrategy[str]:
    """Integers as the command line gives them: [lo, hi], JUNK, and with
    `far` the integers far outside (only for flags that cost nothing when
    accepted)."""
    parts = [st.integers(lo, hi).map(str), JUNK]
    if far:
        parts.append(st.integers(-2**80, 2**80).map(str))
    return st.one_of(*parts)


def floats(lo: float, hi: float, special: bool = True) -> st.SearchStrategy[str]:
    """Floats as the command line gives them: [lo, hi], JUNK, and with
    `special` nan, ±inf, ±0 and the subnormals."""
    parts = [st.floats(lo, hi, allow_nan=False).map(repr), JUNK]
    if special:
        parts.append(st.sampled_from(["nan", "-nan", "inf", "-inf", "-0.0", "0", "5e-324",
                                      "1e-300"]))
    return st.one_of(*parts)


@dataclass(frozen=True)
class FlagCase:
    """A command line with one numeric flag left open: `argv(work, value)`."""

    name: str
    values: st.SearchStrategy[str]
    argv: Callable[[Path, str], list[str]]
    slow: bool = False  # each case renders (CI runs few of them)
    few: bool = False   # its values are few (hypothesis stops when it has tried them all)


def _g(work: Path) -> str:
    return str(work / "g.json")


FLAG_CASES = [
    FlagCase("simulate --seconds", floats(-2.0, 0.5),
             lambda w, v: ["simulate", _g(w), "--seconds", v, "--json"]),
    FlagCase("genome random --seed", ints(-10, 10, far=True),
             lambda w, v: ["genome", "random", "--seed", v]),
    FlagCase("genome random --segments", ints(-3, 40),
             lambda w, v: ["genome", "random", "--segments", v], few=True),
    FlagCase("evolve --seed", ints(-10, 10, far=True),
             lambda w, v: ["evolve", "--out", str(w / "r"), "--overwrite", "--seed", v, *TINY1]),
    FlagCase("evolve --workers", ints(-3, 8),
             lambda w, v: ["evolve", "--out", str(w / "r"), "--overwrite", "--workers", v,
                           *TINY1], few=True),
    FlagCase("train --seed", ints(-10, 10, far=True),
             lambda w, v: ["train", "--creature", _g(w), "--path", "left", "--overwrite",
                           "--out", str(w / "t"), "--seed", v, *TINY2]),
    FlagCase("train --workers", ints(-3, 8),
             lambda w, v: ["train", "--creature", _g(w), "--path", "left", "--overwrite",
                           "--out", str(w / "t"), "--workers", v, *TINY2], few=True),
    FlagCase("train --paths random:K", ints(-3, 3),
             lambda w, v: ["train", "--creature", _g(w), "--paths", f"random:{v}",
                           "--overwrite", "--out", str(w / "t"), *TINY2], few=True),
    FlagCase("render --width/--height", ints(-3, 24),
             lambda w, v: ["render", _g(w), "-o", str(w / "x.png"), "--seconds", "0.2",
                           "--frame", "0.1", "--width", v, "--height", v],
             slow=True, few=True),
    FlagCase("render --frame", floats(-2.0, 0.5),
             lambda w, v: ["render", _g(w), "-o", str(w / "x.png"), "--seconds", "0.2",
                           "--width", "16", "--height", "16", "--frame", v], slow=True),
    FlagCase("render --every", ints(-3, 6),
             lambda w, v: ["render", _g(w), "--strip", "-o", str(w / "x.png"), "--seconds",
                           "0.2", "--width", "16", "--height", "16", "--every", v],
             slow=True, few=True),
    FlagCase("render --fps", floats(-5.0, 30.0),
             lambda w, v: ["render", _g(w), "-o", str(w / "x.gif"), "--seconds", "0.1",
                           "--width", "16", "--height", "16", "--fps", v], slow=True),
    FlagCase("view --port", ints(-5, 70000, far=True),
             lambda w, v: ["view", _g(w), *NO_HOST, "--seconds", "0.2", "--port", v]),
    FlagCase("view --seconds", floats(-2.0, 0.5),
             lambda w, v: ["view", _g(w), *NO_HOST, "--port", "8097", "--seconds", v]),
]


def workspace(d: Path) -> Path:
    """A folder for the flag cases: g.json, the glider."""
    (d / "g.json").write_text(GLIDER.read_text())
    return d


# ------------------------------------------------------------ run folders
def tiny_runs(d: Path) -> dict[str, Path]:
    """A tiny finished stage-1 and stage-2 run in `d` (what the file cases damage)."""
    workspace(d)
    for argv in (["evolve", "--out", str(d / "s1"), *TINY1[:-1], "fitness.steps=10",
                  "--set", "ga.generations=2"],
                 ["train", "--creature", _g(d), "--path", "left", "--out", str(d / "s2"),
                  "--preset", "paper", *TINY2[:-1], "stage2.steps=10",
                  "--set", "stage2.generations=2"]):
        code, _, err = run_cli(argv)
        assert code == 0, err
    return {"stage1": d / "s1", "stage2": d / "s2"}


json_scalars = st.one_of(st.none(), st.booleans(), st.integers(-10**20, 10**20),
                         st.floats(allow_nan=False, allow_infinity=False),
                         st.text(max_size=6))
json_values = st.recursive(json_scalars, lambda inner: st.one_of(
    st.lists(inner, max_size=3), st.dictionaries(st.text(max_size=6), inner, max_size=3)),
    max_leaves=8)


def _places(doc: Any, prefix: tuple = ()) -> list[tuple]:
    out = [prefix]
    if isinstance(doc, dict):
        for k, v in doc.items():
            out += _places(v, (*prefix, k))
    elif isinstance(doc, list):
        for i, v in enumerate(doc[:6]):  # the first few items of a long list
            out += _places(v, (*prefix, i))
    return out


def mutate(draw: st.DrawFn, doc: Any) -> Any:
    """`doc` with one or two places replaced or deleted (the root too)."""
    for _ in range(draw(st.integers(1, 2))):
        where = draw(st.sampled_from(_places(doc)))
        if not where:
            doc = draw(json_values)
            continue
        parent = doc
        for k in where[:-1]:
            parent = parent[k]
        if draw(st.booleans()):
            parent[where[-1]] = draw(json_values)
        else:
            del parent[where[-1]]
    return doc


RESUME = {"stage1": ["evolve", "--resume", "--quiet", "--set", "ga.generations=3"],
          "stage2": ["train", "--resume", "--quiet"]}  # (train --resume changes no setting)


@st.composite
def damaged_run(draw: st.DrawFn, runs: dict[str, Path], into: Path) -> list[str]:
    """A copy of a finished run at `into` with one file damaged (meta.json,
    train.json, history.csv, or a checkpoint field re-signed with a valid
    checksum); the command that reads it (`--resume`, or `plot` for history.csv)."""
    stage = draw(st.sampled_from(["stage1", "stage2"]))
    what = draw(st.sampled_from(["meta", "checkpoint", "history"] +
                                (["train"] if stage == "stage2" else [])))
    if into.exists():
        shutil.rmtree(into)
    shutil.copytree(runs[stage], into)
    resume = [RESUME[stage][0], "--out", str(into), *RESUME[stage][1:]]
    if what in ("meta", "train"):
        f = into / f"{what}.json"
        f.write_text(json.dumps(mutate(draw, json.loads(f.read_text()))))
        return resume
    if what == "history":
        text = (into / "history.csv").read_bytes()
        cut = draw(st.integers(0, len(text)))
        junk = draw(st.one_of(st.binary(max_size=8),
                              st.text(alphabet="0123456789.,-+einaf\"\n\r\x00", max_size=12)
                              .map(str.encode)))
        (into / "history.csv").write_bytes(text[:cut] + junk + text[cut + len(junk):])
        # plot reads the history first; a run that gets past it draws its figures (slow),
        # so the flight is as short as it can be
        return ["plot", str(into), "-o", str(into / "p"), "--seconds", "0.05"]
    doc = load_checkpoint(into / "checkpoint.json", stage)
    body = {k: v for k, v in doc.items() if k not in ("format", "version", "stage")}
    body = mutate(draw, body)
    if not isinstance(body, dict):
        body = {"state": body}
    (into / "checkpoint.prev.json").unlink(missing_ok=True)
    RunDir(into).write_checkpoint(stage, _finite(body))
    (into / "checkpoint.prev.json").unlink(missing_ok=True)
    return resume


def _finite(doc: Any) -> Any:
    """JSON cannot hold nan or inf (a checkpoint is written without them)."""
    if isinstance(doc, float) and not math.isfinite(doc):
        return 0.0
    if isinstance(doc, dict):
        return {k: _finite(v) for k, v in doc.items()}
    if isinstance(doc, list):
        return [_finite(v) for v in doc]
    return doc
