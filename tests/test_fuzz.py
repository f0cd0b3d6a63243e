"""No input crashes patagia's loaders: mutated, random and truncated genomes,
configs, overrides, paths, brains and checkpoints each give the loader's own
error class (a ValueError with a one-line message) or load cleanly; and at the
command line bad files exit 2 with one line on stderr, overwriting nothing."""

from __future__ import annotations

import copy
import json
import os
import subprocess
import sys
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from support.fuzzing import FLAG_CASES, check, damaged_run, tiny_runs, workspace

from patagia.model.brain import Brain, BrainError, Layout
from patagia.model.config import Config, ConfigError
from patagia.model.genome import Genome, GenomeError, random_genome
from patagia.model.paths import PathError, builtin, load_path
from patagia.runs import RunDir, RunDirError, load_checkpoint

FAST = settings(max_examples=300, deadline=None, derandomize=True,
                suppress_health_check=[HealthCheck.too_slow])

# ------------------------------------------------------------------ helpers
json_scalars = st.one_of(st.none(), st.booleans(), st.integers(-10**30, 10**30),
                         st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=12))
json_values = st.recursive(json_scalars, lambda inner: st.one_of(
    st.lists(inner, max_size=4), st.dictionaries(st.text(max_size=8), inner, max_size=4)),
    max_leaves=12)


def loads_or_refuses(load: Callable[[], Any], error: type[ValueError]) -> Any:
    """Run a loader on bad input: it may succeed, or raise `error` with one line;
    anything else (TypeError, KeyError, a second line...) fails the test."""
    try:
        return load()
    except error as e:
        msg = str(e)
        assert msg.strip(), f"{error.__name__} without a message"
        assert "\n" not in msg, f"{error.__name__} message spans lines: {msg!r}"
        return None


def _paths(doc: Any, prefix: tuple = ()) -> list[tuple]:
    """Every location inside a JSON document (the root too)."""
    out = [prefix]
    if isinstance(doc, dict):
        for k, v in doc.items():
            out += _paths(v, (*prefix, k))
    elif isinstance(doc, list):
        for i, v in enumerate(doc):
            out += _paths(v, (*prefix, i))
    return out


@st.composite
def mutated(draw: st.DrawFn, valid: dict) -> Any:
    """`valid` with one to three places replaced, deleted or given an extra key."""
    doc = copy.deepcopy(valid)
    for _ in range(draw(st.integers(1, 3))):
        places = _paths(doc)
        where = draw(st.sampled_from(places))
        action = draw(st.sampled_from(["replace", "delete", "add"]))
        if not where:
            if action == "replace":
                doc = draw(json_values)
            continue
        parent = doc
        for k in where[:-1]:
            parent = parent[k]
        key = where[-1]
        if action == "replace":
            parent[key] = draw(json_values)
        elif action == "delete":
            del parent[key]
        elif isinstance(parent, dict):
            parent[draw(st.text(max_size=8))] = draw(json_values)
        else:
            parent.insert(key, draw(json_values))
    return doc


CFG = Config()
GENOME = random_genome(np.random.default_rng(0), CFG.genome).to_dict()
GENOME_TEXT = json.dumps(GENOME, indent=1)


# ------------------------------------------------------------------ genomes
@FAST
@given(mutated(GENOME))
def test_mutated_genome_json_is_loaded_or_refused_with_genome_error(doc: Any) -> None:
    text = json.dumps(doc)
    g = loads_or_refuses(lambda: Genome.from_json(text, CFG.genome), GenomeError)
    if g is not None:  # what loads round-trips
        assert Genome.from_json(g.to_json(), CFG.genome) == g


@FAST
@given(json_values)
def test_random_json_value_is_refused_with_genome_error(value: Any) -> None:
    assert loads_or_refuses(lambda: Genome.from_dict(value, CFG.genome), GenomeError) is None


@FAST
@given(st.integers(0, len(GENOME_TEXT) - 1), st.text(max_size=5))
def test_truncated_genome_text_is_refused_with_genome_error(cut: int, tail: str) -> None:
    text = GENOME_TEXT[:cut] + tail
    loads_or_refuses(lambda: Genome.from_json(text, CFG.genome), GenomeError)


@FAST
@given(st.binary(max_size=64))
def test_genome_file_of_random_bytes_is_refused_with_genome_error(data: bytes) -> None:
    with tempfile.TemporaryDirectory() as d:
        f = Path(d) / "g.json"
        f.write_bytes(data)
        assert loads_or_refuses(lambda: Genome.load(f, CFG.genome), GenomeError) is None


# ------------------------------------------------------------------ configs
CONFIG_DICT = CFG.to_dict()
CONFIG_TOML = CFG.dumps()
KEYS = [f"{s}.{k}" for s, sec in CONFIG_DICT.items() for k in sec]


@FAST
@given(mutated(CONFIG_DICT))
def test_mutated_config_dict_is_loaded_or_refused_with_config_error(doc: Any) -> None:
    loads_or_refuses(lambda: Config.from_dict(doc), ConfigError)


@FAST
@given(st.data())
def test_fuzzed_config_toml_is_loaded_or_refused_with_config_error(data: st.DataObject) -> None:
    lines = CONFIG_TOML.splitlines()
    for _ in range(data.draw(st.integers(1, 3))):
        i = data.draw(st.integers(0, len(lines) - 1))
        how = data.draw(st.sampled_from(["value", "line", "cut"]))
        if how == "value" and "=" in lines[i]:
            key = lines[i].split("=", 1)[0]
            lines[i] = key + "= " + data.draw(st.sampled_from(
                ["nan", "inf", "-1", "1e400", "[1]", "[1, 2, 3]", '"x"', "true", "{a = 1}",
                 "0", "1e-300", "[nan, 1]", "[2, 1]", "99999999999999999999"]))
        elif how == "line":
            lines[i] = data.draw(st.text(max_size=20))
        else:
            lines = lines[:i]
            break
    with tempfile.TemporaryDirectory() as d:
        f = Path(d) / "c.toml"
        f.write_text("\n".join(lines) + "\n")
        loads_or_refuses(lambda: Config.load(f), ConfigError)


@FAST
@given(st.binary(max_size=48))
def test_config_file_of_random_bytes_is_refused_with_config_error(data: bytes) -> None:
    with tempfile.TemporaryDirectory() as d:
        f = Path(d) / "c.toml"
        f.write_bytes(b"[ga]\n" + data)
        loads_or_refuses(lambda: Config.load(f), ConfigError)


@FAST
@given(st.lists(st.tuples(st.one_of(st.sampled_from(KEYS), st.text(max_size=12)),
                          st.sampled_from(["=", "", "=="]),
                          st.one_of(st.text(max_size=12), st.sampled_from(
                              ["nan", "-inf", "[1, 2]", "[1.5, 2]", "1e999", "true", "-5",
                               "0.5", "[[1]]", "{}", '"ga"', "cmaes"]))),
                min_size=1, max_size=3))
def test_random_set_overrides_are_applied_or_refused_with_config_error(items) -> None:
    cfg = Config()
    loads_or_refuses(lambda: cfg.apply_overrides([k + eq + v for k, eq, v in items]),
                     ConfigError)


# -------------------------------------------------------------------- paths
PATH_DOC = builtin("left").to_dict()
PATH_CSV = "x,y,z\n" + "\n".join(",".join(repr(c) for c in p)
                                 for p in builtin("zigzag").waypoints[:8]) + "\n"


@FAST
@given(mutated(PATH_DOC))
def test_mutated_path_json_is_loaded_or_refused_with_path_error(doc: Any) -> None:
    with tempfile.TemporaryDirectory() as d:
        f = Path(d) / "p.json"
        f.write_text(json.dumps(doc))
        p = loads_or_refuses(lambda: load_path(f), PathError)
        if p is not None:
            assert p.waypoints.shape[1] == 3 and np.all(np.isfinite(p.waypoints))


@FAST
@given(st.integers(0, len(PATH_CSV)), st.text(alphabet="0123456789.,-+eEnaifx \n", max_size=12),
       st.sampled_from([".csv", ".json"]))
def test_fuzzed_path_csv_is_loaded_or_refused_with_path_error(cut: int, junk: str,
                                                             suffix: str) -> None:
    with tempfile.TemporaryDirectory() as d:
        f = Path(d) / f"p{suffix}"
        f.write_text(PATH_CSV[:cut] + junk + PATH_CSV[cut:])
        loads_or_refuses(lambda: load_path(f), PathError)


@FAST
@given(st.binary(max_size=48), st.sampled_from([".csv", ".json"]))
def test_path_file_of_random_bytes_is_refused_with_path_error(data: bytes, suffix: str) -> None:
    with tempfile.TemporaryDirectory() as d:
        f = Path(d) / f"p{suffix}"
        f.write_bytes(data)
        loads_or_refuses(lambda: load_path(f), PathError)


# ------------------------------------------------------------------- brains
_G = Genome.from_dict(GENOME, CFG.genome)
_LAYOUT = Layout(n_dofs=_G.n_dofs, n_hidden=2)  # a small vector keeps mutation fast
BRAIN = Brain(_G, _LAYOUT, np.linspace(-1, 1, _LAYOUT.n_weights)).to_dict()


@FAST
@given(mutated(BRAIN))
def test_mutated_brain_is_loaded_or_refused_with_brain_error(doc: Any) -> None:
    b = loads_or_refuses(lambda: Brain.from_dict(doc, CFG.genome), BrainError)
    if b is not None:
        assert b.weights.shape == (b.layout.n_weights,)


@FAST
@given(st.binary(max_size=48))
def test_brain_file_of_random_bytes_is_refused_with_brain_error(data: bytes) -> None:
    with tempfile.TemporaryDirectory() as d:
        f = Path(d) / "b.json"
        f.write_bytes(data)
        assert loads_or_refuses(lambda: Brain.load(f, CFG.genome), BrainError) is None


# -------------------------------------------------------------- checkpoints
@FAST
@given(st.one_of(st.binary(max_size=48), json_values.map(lambda v: json.dumps(v).encode())))
def test_run_folder_with_a_broken_meta_json_is_refused_with_run_dir_error(data: bytes) -> None:
    with tempfile.TemporaryDirectory() as d:
        (Path(d) / "meta.json").write_bytes(data)
        assert loads_or_refuses(lambda: RunDir.open(d, "stage1"), RunDirError) is None

@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory: pytest.TempPathFactory) -> tuple[bytes, dict]:
    run = RunDir.create(tmp_path_factory.mktemp("ckpt") / "run", "stage1", seed=1)
    state = {"generation": 2, "population": [GENOME, GENOME], "fitness": [1.5, -2.25e-05],
             "rng": np.random.default_rng(4).bit_generator.state, "history": [{"best": 1.5}]}
    run.write_checkpoint("stage1", state)
    return run.checkpoint_path.read_bytes(), load_checkpoint(run.checkpoint_path, "stage1")


@settings(FAST, max_examples=300)
@given(data=st.data())
def test_bit_flipped_or_truncated_checkpoint_is_refused_with_run_dir_error(
        checkpoint: tuple[bytes, dict], data: st.DataObject) -> None:
    good, doc = checkpoint
    raw = bytearray(good)
    if data.draw(st.booleans(), label="truncate"):
        raw = raw[:data.draw(st.integers(0, len(raw) - 1))]
    else:
        for _ in range(data.draw(st.integers(1, 3))):
            i = data.draw(st.integers(0, len(raw) - 1))
            raw[i] ^= 1 << data.draw(st.integers(0, 7))
    with tempfile.TemporaryDirectory() as d:
        f = Path(d) / "checkpoint.json"
        f.write_bytes(bytes(raw))
        loaded = loads_or_refuses(lambda: load_checkpoint(f, "stage1"), RunDirError)
    # only a flip that keeps the meaning (1e-05 vs 1E-05, a trailing newline) may load
    assert loaded is None or loaded == doc


# ---------------------------------------------------------------------- CLI
def _patagia(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    env = {**os.environ, "COLUMNS": "200"}
    return subprocess.run([sys.executable, "-m", "patagia.cli", *args], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=120)


def _one_line_exit_2(done: subprocess.CompletedProcess) -> None:
    assert done.returncode == 2, done.stderr
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("patagia: "), done.stderr


def test_cli_bad_files_exit_2_with_one_line(tmp_path: Path) -> None:
    (tmp_path / "bad.json").write_text(GENOME_TEXT[:200])
    (tmp_path / "bad.toml").write_text("[ga]\npopulation = -3\n")
    (tmp_path / "bad.csv").write_text("x,y,z\n0,0,0\n1,2\n")
    (tmp_path / "g.json").write_text(GENOME_TEXT)
    for args in (["simulate", "bad.json"],
                 ["evolve", "--config", "bad.toml", "--out", "run"],
                 ["simulate", "g.json", "--brain", "bad.json", "--path", "straight"],
                 ["train", "--creature", "g.json", "--path", "bad.csv", "--out", "t"]):
        _one_line_exit_2(_patagia(*args, cwd=tmp_path))
    assert not (tmp_path / "run").exists() and not (tmp_path / "t").exists()


def test_cli_refused_evolve_overwrites_nothing(tmp_path: Path) -> None:
    run = tmp_path / "run"
    flags = ["--seed", "1", "--set", "ga.population=4", "--set", "ga.generations=1",
             "--set", "fitness.steps=20", "--quiet"]
    assert _patagia("evolve", "--out", "run", *flags, cwd=tmp_path).returncode == 0
    before = {p: (p.read_bytes(), p.stat().st_mtime_ns) for p in run.rglob("*") if p.is_file()}
    assert run / "best.json" in before and run / "checkpoint.json" in before
    _one_line_exit_2(_patagia("evolve", "--out", "run", *flags, cwd=tmp_path))
    # a corrupted checkpoint pair is refused on --resume, and left as it is
    for name in ("checkpoint.json", "checkpoint.prev.json"):
        (run / name).write_bytes((run / name).read_bytes()[:-40] if (run / name).exists()
                                 else b"{")
    damaged = {p: p.read_bytes() for p in run.rglob("*") if p.is_file()}
    _one_line_exit_2(_patagia("evolve", "--out", "run", "--resume",
                              "--set", "ga.generations=3", cwd=tmp_path))
    after = {p: p.read_bytes() for p in run.rglob("*") if p.is_file()}
    assert after == damaged
    assert {p: b for p, (b, _) in before.items() if "checkpoint" not in p.name} == \
        {p: b for p, b in after.items() if "checkpoint" not in p.name}


@pytest.fixture(scope="module")
def finished_runs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """A tiny finished stage-1 run and a tiny finished stage-2 run on its creature."""
    d = tmp_path_factory.mktemp("runs")
    tiny = ["--set", "ga.population=4", "--set", "ga.generations=1", "--set",
            "fitness.steps=20", "--quiet"]
    assert _patagia("evolve", "--out", "s1", *tiny, cwd=d).returncode == 0
    done = _patagia("train", "--creature", "s1", "--path", "left", "--out", "s2", "--quiet",
                    "--set", "stage2.population=4", "--set", "stage2.generations=1",
                    "--set", "stage2.steps=20", cwd=d)
    assert done.returncode == 0, done.stderr
    return {"stage1": d / "s1", "stage2": d / "s2"}


@pytest.mark.parametrize("stage,name,damage", [
    ("stage1", "meta.json", b"{\"format\": 3"),
    ("stage1", "config.toml", b"[ga\npopulation = 4\n"),
    ("stage1", "config.toml", b"\xff\xfe[ga]\n"),
    ("stage1", "checkpoint.json", b"\x00" * 8),
    ("stage2", "meta.json", b"[]"),
    ("stage2", "checkpoint.json", b"{}"),
    ("stage2", "train.json", None),
    ("stage2", "train.json", b"[1, 2]"),
    ("stage2", "config.toml", b"\xff"),
])
def test_cli_resume_of_a_damaged_run_folder_exits_2_with_one_line(
        finished_runs: dict[str, Path], tmp_path: Path, stage: str, name: str,
        damage: bytes | None) -> None:
    import shutil

    run = tmp_path / "run"
    shutil.copytree(finished_runs[stage], run)
    if damage is None:
        (run / name).unlink()
    else:
        (run / name).write_bytes(damage)
        if name == "checkpoint.json":
            (run / "checkpoint.prev.json").unlink(missing_ok=True)
    more = ["--set", "ga.generations=3"] if stage == "stage1" else []
    command = "evolve" if stage == "stage1" else "train"
    _one_line_exit_2(_patagia(command, "--out", "run", "--resume", "--quiet", *more,
                              cwd=tmp_path))


# ------------------------------------------- the CLI's numeric flags, in process
# (tests/support/fuzzing.py; experiments/fuzz_long.py runs the same cases for long)
CLI = settings(max_examples=15, deadline=None, derandomize=True,
               suppress_health_check=[HealthCheck.too_slow,
                                      HealthCheck.function_scoped_fixture])
@pytest.fixture(scope="module")
def flag_work(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return workspace(tmp_path_factory.mktemp("flags"))


def _flag_params(slow: bool) -> list:
    return [pytest.param(c, id=c.name) for c in FLAG_CASES if c.slow == slow]


@pytest.mark.parametrize("case", _flag_params(slow=False))
@CLI
@given(data=st.data())
def test_cli_numeric_flag_exits_0_or_2_with_at_most_one_line(flag_work: Path, case,
                                                             data: st.DataObject) -> None:
    check(case.argv(flag_work, data.draw(case.values, label=case.name)))


@pytest.mark.parametrize("case", _flag_params(slow=True))
@settings(CLI, max_examples=3)
@given(data=st.data())
def test_cli_render_flag_exits_0_or_2_with_at_most_one_line(flag_work: Path, case,
                                                            data: st.DataObject) -> None:
    check(case.argv(flag_work, data.draw(case.values, label=case.name)))


@pytest.fixture(scope="module")
def small_runs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    return tiny_runs(tmp_path_factory.mktemp("small_runs"))


@settings(CLI, max_examples=40)
@given(data=st.data())
def test_cli_damaged_run_folder_file_exits_0_or_2_with_at_most_one_line(
        small_runs: dict[str, Path], tmp_path: Path, data: st.DataObject) -> None:
    check(data.draw(damaged_run(small_runs, tmp_path / "damaged"), label="command"))
