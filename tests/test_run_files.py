"""Run-folder files without a checksum (meta.json, train.json, history.csv) and
checkpoints re-signed with bad content are checked like checkpoints: every
command that reads them (evolve/train --resume, plot, view, simulate RUN) ends
in one line and exit 2, never a traceback. A run killed before its first
checkpoint resumes from generation 0, to the same result as a run never killed."""

from __future__ import annotations

import contextlib
import json
import shutil
import subprocess
from collections.abc import Callable
from pathlib import Path

import pytest
from support.fuzzing import run_cli

from patagia.runs import RunDir, load_checkpoint

ROOT = Path(__file__).parent.parent
GLIDER = ROOT / "examples" / "glider.json"
# 192.0.2.1 is TEST-NET-1, never an address of this machine: a `view` that got as far
# as serving fails to bind (a bind sends nothing) instead of serving
NO_HOST = ["--host", "192.0.2.1", "--port", "8097"]


def patagia(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    """`patagia ARGS` in `cwd`, in this process (an exception fails the test)."""
    with contextlib.chdir(cwd):
        code, out, err = run_cli(list(args))
    return subprocess.CompletedProcess(list(args), code, out, err)


def one_line_exit_2(done: subprocess.CompletedProcess, needle: str = "") -> str:
    assert done.returncode == 2, (done.returncode, done.stderr[-2000:])
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("patagia: "), done.stderr[-2000:]
    assert needle in lines[0], lines[0]
    return lines[0]


TINY1 = ["--quiet", "--set", "ga.population=4", "--set", "ga.generations=1",
         "--set", "fitness.steps=20"]
TINY2 = ["--quiet", "--set", "stage2.population=4", "--set", "stage2.generations=1",
         "--set", "stage2.steps=20"]


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """A tiny finished stage-1 run and a tiny finished stage-2 run."""
    d = tmp_path_factory.mktemp("runs")
    (d / "g.json").write_text(GLIDER.read_text())
    done = patagia("evolve", "--out", "s1", *TINY1, cwd=d)
    assert done.returncode == 0, done.stderr
    # the paper's GA: its checkpoint holds a population, which the damage cases edit
    done = patagia("train", "--creature", "g.json", "--path", "left", "--out", "s2",
                   "--preset", "paper", *TINY2, cwd=d)
    assert done.returncode == 0, done.stderr
    return {"stage1": d / "s1", "stage2": d / "s2"}


def _copy(runs: dict[str, Path], stage: str, tmp_path: Path) -> Path:
    return Path(shutil.copytree(runs[stage], tmp_path / "run"))


def _edit_json(f: Path, edit: Callable[[dict], None]) -> None:
    doc = json.loads(f.read_text())
    edit(doc)
    f.write_text(json.dumps(doc))


def _resign(run: Path, stage: str, edit: Callable[[dict], None]) -> None:
    """Rewrite the run's checkpoint with `edit` applied and a valid checksum."""
    doc = load_checkpoint(run / "checkpoint.json", stage)
    edit(doc)
    state = {k: v for k, v in doc.items() if k not in ("format", "version", "stage")}
    (run / "checkpoint.prev.json").unlink(missing_ok=True)
    RunDir(run).write_checkpoint(stage, state)
    (run / "checkpoint.prev.json").unlink(missing_ok=True)


RESUME = {"stage1": ["evolve", "--out", "run", "--resume", "--quiet",
                     "--set", "ga.generations=2"],
          # (train --resume changes no setting: a finished run writes its result again)
          "stage2": ["train", "--out", "run", "--resume", "--quiet"]}
READERS = [["plot", "run", "-o", "p"], ["view", "run", *NO_HOST],
           ["simulate", "run", "--seconds", "0.5"]]


# ------------------------------------------------------------ meta.json
@pytest.mark.parametrize("stage", ["stage1", "stage2"])
@pytest.mark.parametrize("seed", ["x", -1, 1.5, True, None])
def test_a_meta_json_seed_that_is_not_a_count_is_one_line_everywhere(
        runs, tmp_path: Path, stage: str, seed) -> None:
    run = _copy(runs, stage, tmp_path)
    _edit_json(run / "meta.json", lambda m: m.__setitem__("seed", seed))
    for args in (RESUME[stage], *READERS):
        one_line_exit_2(patagia(*args, cwd=tmp_path), "meta.json")


@pytest.mark.parametrize("stage", [3, None, ["stage1"]])
def test_a_meta_json_stage_that_is_not_a_string_is_one_line(runs, tmp_path: Path,
                                                            stage) -> None:
    run = _copy(runs, "stage1", tmp_path)
    _edit_json(run / "meta.json", lambda m: m.__setitem__("stage", stage))
    for args in (RESUME["stage1"], *READERS):
        one_line_exit_2(patagia(*args, cwd=tmp_path), "meta.json")


# ------------------------------------------------------------ train.json
@pytest.mark.parametrize("key,value", [
    ("path", "oops"), ("path", {"name": "p", "waypoints": [[0, 0, 0]]}),
    ("path", {"name": "p", "waypoints": [[0, 0, 0], [1, "a", 0]]}), ("path", {"name": 3}),
    ("init", "x"), ("init", [1.0, "a"]), ("init", [1e400]), ("genome", []),
    ("seed", "x"), ("seed", -2), ("paths", 4), ("optimizer", 1),
])
def test_a_bad_train_json_is_one_line_everywhere(runs, tmp_path: Path, key: str,
                                                 value) -> None:
    run = _copy(runs, "stage2", tmp_path)
    _edit_json(run / "train.json", lambda m: m.__setitem__(key, value))
    commands = [RESUME["stage2"]]
    if key in ("path", "seed", "paths"):  # what plot and view read of train.json
        commands += READERS[:2]
    for args in commands:
        one_line_exit_2(patagia(*args, cwd=tmp_path), "train.json")


# ------------------------------------------------------------ history.csv
@pytest.mark.parametrize("stage", ["stage1", "stage2"])
@pytest.mark.parametrize("data", [b"\xff\xfe\x00generation,best\n",
                                  b"generation,best,mean\n0,\"1\x00,2\n",
                                  b"generation,best\n0,1\n", b""])
def test_a_history_csv_that_cannot_be_read_is_one_line_in_plot(runs, tmp_path: Path,
                                                               stage: str, data: bytes) -> None:
    run = _copy(runs, stage, tmp_path)
    (run / "history.csv").write_bytes(data)
    one_line_exit_2(patagia("plot", "run", "-o", "p", cwd=tmp_path), "history.csv")


# ------------------------------------------------------------ checkpoints
@pytest.mark.parametrize("stage", ["stage1", "stage2"])
def test_a_checkpoint_that_is_a_folder_is_one_line(runs, tmp_path: Path, stage: str) -> None:
    run = _copy(runs, stage, tmp_path)
    (run / "checkpoint.json").unlink()
    (run / "checkpoint.prev.json").unlink(missing_ok=True)
    (run / "checkpoint.json").mkdir()
    one_line_exit_2(patagia(*RESUME[stage], cwd=tmp_path), "checkpoint")


BAD_RNGS = [{"bit_generator": "nope", "state": 3}, {"bit_generator": "PCG64"}, "x", [],
            {"bit_generator": "PCG64", "state": {"state": -1, "inc": "a"}, "has_uint32": 0,
             "uinteger": 0}]


@pytest.mark.parametrize("rng", BAD_RNGS)
def test_a_resigned_stage1_checkpoint_with_a_bad_rng_is_one_line(runs, tmp_path: Path,
                                                                 rng) -> None:
    run = _copy(runs, "stage1", tmp_path)
    _resign(run, "stage1", lambda d: d.__setitem__("rng", rng))
    one_line_exit_2(patagia(*RESUME["stage1"], cwd=tmp_path), "checkpoint")


@pytest.mark.parametrize("rng", BAD_RNGS)
def test_a_resigned_stage2_checkpoint_with_a_bad_rng_is_one_line(runs, tmp_path: Path,
                                                                 rng) -> None:
    run = _copy(runs, "stage2", tmp_path)
    _resign(run, "stage2", lambda d: d["optimizer"].__setitem__("rng", rng))
    one_line_exit_2(patagia(*RESUME["stage2"], cwd=tmp_path), "checkpoint")


def _set(key: str, value) -> Callable[[dict], None]:
    return lambda d: d.__setitem__(key, value)


def _first_record(key: str, value) -> Callable[[dict], None]:
    return lambda d: d["records"][0].__setitem__(key, value)


@pytest.mark.parametrize("edit", [
    _set("population", "x"), _set("population", [1, 2]), _set("population", []),
    _set("records", [[]] * 4), _first_record("fitness", "x"),
    _first_record("time_aloft", None), _first_record("end_reason", 3),
    _set("generation", -1), _set("generation", "0"), _set("generation", True),
    _set("history", [{}]), _set("evaluations", "x"), _set("fitness", "x"),
], ids=lambda f: "edit")
def test_a_resigned_stage1_checkpoint_with_a_bad_population_is_one_line(runs, tmp_path: Path,
                                                                        edit) -> None:
    run = _copy(runs, "stage1", tmp_path)
    _resign(run, "stage1", edit)
    one_line_exit_2(patagia(*RESUME["stage1"], cwd=tmp_path), "checkpoint")
    one_line_exit_2(patagia("evolve", "--out", "again", "--init", "run", *TINY1,
                            cwd=tmp_path), "checkpoint")


@pytest.mark.parametrize("edit", [
    _set("generation", "1"), _set("generation", 5), _set("check_time", "x"),
    _set("check_time", -1.0), _set("history", [{}]), _set("optimizer", []),
    lambda d: d["optimizer"].__setitem__("population", [[0.0]]),
    lambda d: d["optimizer"].__setitem__("best_x", "x"),
], ids=lambda f: "edit")
def test_a_resigned_stage2_checkpoint_with_bad_fields_is_one_line(runs, tmp_path: Path,
                                                                  edit) -> None:
    run = _copy(runs, "stage2", tmp_path)
    _resign(run, "stage2", edit)
    one_line_exit_2(patagia(*RESUME["stage2"], cwd=tmp_path), "checkpoint")


# ------------------------------------------- resume before the first checkpoint
def _killed_in_generation_0(run: Path, keep_generation_0: bool) -> None:
    """Make a finished run look as a kill during generation 0 leaves it: meta.json,
    config.toml (and init.json, train.json), no checkpoint; with
    `keep_generation_0`, killed after generation 0's file and history were written
    but before its checkpoint."""
    for name in ("checkpoint.json", "checkpoint.prev.json", "best.json", "best.xml"):
        (run / name).unlink(missing_ok=True)
    if not keep_generation_0:
        (run / "history.csv").unlink()
    for f in (run / "generations").iterdir():
        if not (keep_generation_0 and f.name == "gen_0000.json"):
            f.unlink()


def _without_seconds(history: str) -> list[list[str]]:
    rows = [line.split(",") for line in history.splitlines()]
    k = rows[0].index("seconds")
    return [r[:k] + r[k + 1:] for r in rows]


def _same_run(a: Path, b: Path) -> None:
    assert (a / "best.json").read_text() == (b / "best.json").read_text()
    assert (a / "best.xml").read_text() == (b / "best.xml").read_text()
    assert _without_seconds((a / "history.csv").read_text()) == \
        _without_seconds((b / "history.csv").read_text())
    assert sorted(p.name for p in (a / "generations").iterdir()) == \
        sorted(p.name for p in (b / "generations").iterdir())


@pytest.mark.parametrize("keep_generation_0", [False, True])
@pytest.mark.parametrize("init", [False, True])
def test_a_stage1_run_killed_in_generation_0_resumes_to_the_same_result(
        runs, tmp_path: Path, keep_generation_0: bool, init: bool) -> None:
    flags = ["--quiet", "--seed", "2", "--set", "ga.population=6", "--set", "ga.generations=2",
             "--set", "fitness.steps=20"]
    if init:  # generation 0 starts from init.json's genomes
        flags += ["--init", str(runs["stage1"])]
    assert patagia("evolve", "--out", "ref", *flags, cwd=tmp_path).returncode == 0
    assert patagia("evolve", "--out", "cut", *flags, cwd=tmp_path).returncode == 0
    assert (tmp_path / "cut" / "init.json").exists() == init
    _killed_in_generation_0(tmp_path / "cut", keep_generation_0)
    # a plain rerun still refuses the folder; --resume starts generation 0 again
    one_line_exit_2(patagia("evolve", "--out", "cut", *flags, cwd=tmp_path), "--resume")
    done = patagia("evolve", "--out", "cut", "--resume", "--quiet", cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    _same_run(tmp_path / "cut", tmp_path / "ref")


@pytest.mark.parametrize("keep_generation_0", [False, True])
@pytest.mark.parametrize("optimizer", ["ga", "cmaes"])
def test_a_stage2_run_killed_in_generation_0_resumes_to_the_same_result(
        runs, tmp_path: Path, keep_generation_0: bool, optimizer: str) -> None:
    (tmp_path / "g.json").write_text(GLIDER.read_text())
    flags = ["--creature", "g.json", "--path", "left", "--seed", "3", "--quiet",
             "--preset", "paper", "--optimizer", optimizer, "--set", "stage2.population=4",
             "--set", "stage2.generations=2", "--set", "stage2.steps=20"]
    assert patagia("train", "--out", "ref", *flags, cwd=tmp_path).returncode == 0
    assert patagia("train", "--out", "cut", *flags, cwd=tmp_path).returncode == 0
    _killed_in_generation_0(tmp_path / "cut", keep_generation_0)
    done = patagia("train", "--out", "cut", "--resume", "--quiet", cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    _same_run(tmp_path / "cut", tmp_path / "ref")


def test_a_structured_run_begun_before_the_bearing_rate_resumes_with_twelve_gains(
        runs, tmp_path: Path) -> None:
    """A structured run whose train.json starts from 12 values (made before the
    bearing rate, docs/model.md "Stage 2: the structured start") resumes with the
    12 it was started with, not today's 13: its brain's law has 12 and its weights
    are that law's (r = 0)."""
    from patagia.model.brain import Brain
    from patagia.model.structured import N_PARAMS, N_PARAMS_BEFORE_RATE, law_weights

    (tmp_path / "g.json").write_text((ROOT / "examples" / "energy_slow_seed1.json").read_text())
    flags = ["--creature", "g.json", "--path", "left", "--seed", "3", "--quiet",
             "--set", "stage2.population=4", "--set", "stage2.generations=2",
             "--set", "stage2.steps=40"]
    assert patagia("train", "--out", "new", *flags, cwd=tmp_path).returncode == 0
    assert Brain.load(tmp_path / "new" / "best.json").law.size == N_PARAMS
    assert patagia("train", "--out", "old", *flags, cwd=tmp_path).returncode == 0
    run = tmp_path / "old"
    _killed_in_generation_0(run, keep_generation_0=False)
    meta = json.loads((run / "train.json").read_text())
    assert meta["init"] == [0.0] * N_PARAMS
    meta["init"] = [0.0] * N_PARAMS_BEFORE_RATE
    (run / "train.json").write_text(json.dumps(meta))
    done = patagia("train", "--out", "old", "--resume", "--quiet", cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    brain = Brain.load(run / "best.json")
    assert brain.law.size == N_PARAMS_BEFORE_RATE
    assert (law_weights(brain.law, brain.genome, brain.layout) == brain.weights).all()


def test_a_run_with_a_later_generation_and_no_checkpoint_is_not_restarted(
        runs, tmp_path: Path) -> None:
    """Only a run that never finished a generation past 0 starts again: one with
    later generations' files and no checkpoint is refused, its files kept."""
    flags = ["--quiet", "--set", "ga.population=4", "--set", "ga.generations=2",
             "--set", "fitness.steps=20"]
    assert patagia("evolve", "--out", "run", *flags, cwd=tmp_path).returncode == 0
    run = tmp_path / "run"
    for name in ("checkpoint.json", "checkpoint.prev.json"):
        (run / name).unlink()
    before = {p: p.read_bytes() for p in run.rglob("*") if p.is_file()}
    one_line_exit_2(patagia("evolve", "--out", "run", "--resume", "--quiet",
                            "--set", "ga.generations=3", cwd=tmp_path), "no checkpoint")
    assert {p: p.read_bytes() for p in run.rglob("*") if p.is_file()} == before
