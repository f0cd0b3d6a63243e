"""Run folders (runs.py) and the one atomic writer (files.py): a temporary
file is always created fresh (a planted link or a stale file is never written
through), a failed write leaves the old file, every file a run writes is
known (so --overwrite removes it), generations are read in order, and a run
folder is one process's at a time (two real processes)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from patagia import runs
from patagia.files import atomic_open, write_atomic
from patagia.model.config import Config
from patagia.runs import LOCK_FILE, RUN_DIRS, RUN_FILES, RunDir, RunDirError

PATAGIA = [sys.executable, "-m", "patagia.cli"]


# ------------------------------------------------------------- atomic writes
def test_a_planted_link_at_the_temporary_name_is_never_written_through(tmp_path):
    outside = tmp_path / "outside.txt"
    outside.write_text("keep me\n")
    run = tmp_path / "run"
    run.mkdir()
    (run / "history.csv.tmp").symlink_to(outside)
    RunDir(run).write_history(["generation", "best"], [{"generation": 0, "best": 1.5}])
    assert outside.read_text() == "keep me\n"
    assert (run / "history.csv").read_text() == "generation,best\n0,1.5\n"
    assert not (run / "history.csv").is_symlink()
    assert not os.path.lexists(run / "history.csv.tmp")


def test_a_planted_hard_link_or_stale_file_at_the_temporary_name_is_replaced(tmp_path):
    outside = tmp_path / "outside.json"
    outside.write_text("keep me\n")
    os.link(outside, tmp_path / "best.json.tmp")  # the same file under the temporary name
    write_atomic(tmp_path / "best.json", "{}\n")
    assert outside.read_text() == "keep me\n"
    assert (tmp_path / "best.json").read_text() == "{}\n"
    assert os.stat(tmp_path / "best.json").st_ino != os.stat(outside).st_ino
    (tmp_path / "x.tmp").write_text("left by a killed run")
    write_atomic(tmp_path / "x", b"\x00\x01")
    assert (tmp_path / "x").read_bytes() == b"\x00\x01"
    assert not (tmp_path / "x.tmp").exists()


def test_a_failed_write_keeps_the_old_file_and_leaves_no_temporary(tmp_path):
    target = tmp_path / "config.toml"
    target.write_text("old\n")
    with pytest.raises(RuntimeError), atomic_open(target) as f:
        f.write("half of the new")
        raise RuntimeError("disk on fire")
    assert target.read_text() == "old\n"
    assert list(tmp_path.iterdir()) == [target]


def test_a_checkpoint_keeps_the_previous_one(tmp_path):
    run = RunDir(tmp_path)
    run.write_checkpoint("stage1", {"generation": 0})
    run.write_checkpoint("stage1", {"generation": 1})
    assert json.loads(run.checkpoint_path.read_text())["generation"] == 1
    assert json.loads(run.previous_checkpoint_path.read_text())["generation"] == 0
    (tmp_path / "checkpoint.json.tmp").symlink_to(tmp_path / "elsewhere")
    run.write_checkpoint("stage1", {"generation": 2})
    assert not (tmp_path / "elsewhere").exists()
    assert runs.load_checkpoint(run.checkpoint_path, "stage1")["generation"] == 2
    assert runs.load_checkpoint(run.previous_checkpoint_path, "stage1")["generation"] == 1


def test_a_checkpoint_is_never_missing_while_the_next_one_is_written(tmp_path, monkeypatch):
    """Keeping the previous checkpoint once moved checkpoint.json away before the
    new one took its name: a reader (or a kill) in between found none. Now
    every rename leaves it in place, the old one or the new; and where the
    system has no hard links, the previous one is a copy."""
    from patagia import files

    run = RunDir(tmp_path)
    run.write_checkpoint("stage1", {"generation": 0})
    real = os.replace
    seen = []

    def replace(src, dst):
        seen.append(run.checkpoint_path.exists())
        real(src, dst)

    monkeypatch.setattr(files.os, "replace", replace)
    run.write_checkpoint("stage1", {"generation": 1})
    assert seen and all(seen)
    monkeypatch.setattr(files.os, "link", lambda *a, **k: (_ for _ in ()).throw(OSError()))
    run.write_checkpoint("stage1", {"generation": 2})
    assert runs.load_checkpoint(run.checkpoint_path, "stage1")["generation"] == 2
    assert runs.load_checkpoint(run.previous_checkpoint_path, "stage1")["generation"] == 1
    assert sorted(p.name for p in tmp_path.iterdir()) == ["checkpoint.json",
                                                          "checkpoint.prev.json"]


def test_a_brain_is_saved_atomically(tmp_path):
    import numpy as np

    from patagia.model.brain import Brain, Layout
    from patagia.model.genome import random_genome

    g = random_genome(np.random.default_rng(0), Config().genome)
    layout = Layout.for_genome(g, 0.5)
    outside = tmp_path / "outside"
    outside.write_text("keep me")
    (tmp_path / "b.json.tmp").symlink_to(outside)
    Brain(g, layout, np.zeros(layout.n_weights)).save(tmp_path / "b.json")
    assert outside.read_text() == "keep me"
    assert Brain.load(tmp_path / "b.json").layout == layout


@pytest.mark.parametrize("kind", ["config", "genome", "path_json", "path_csv"])
def test_plain_data_saves_are_atomic(tmp_path, kind, monkeypatch):
    """Config, Genome and FlightPath save through patagia.files as Brain does:
    a save interrupted at its rename leaves the old file whole (its temporary
    file, a fresh one, goes with the next save), and a planted link at the
    temporary name is not written through."""
    import numpy as np

    from patagia import files
    from patagia.model.genome import random_genome
    from patagia.model.paths import builtin

    thing = {"config": Config(), "genome": random_genome(np.random.default_rng(0), Config().genome),
             "path_json": builtin("left"), "path_csv": builtin("left")}[kind]
    target = tmp_path / ("p.csv" if kind == "path_csv" else "f.json")
    target.write_text("old")
    outside = tmp_path / "outside"
    outside.write_text("keep me")
    tmp = files.temporary_path(target, False)
    tmp.symlink_to(outside)

    def interrupted(*_):
        raise KeyboardInterrupt

    with monkeypatch.context() as m:
        m.setattr(files.os, "replace", interrupted)
        with pytest.raises(KeyboardInterrupt):
            thing.save(target)
    assert target.read_text() == "old" and outside.read_text() == "keep me"
    assert not tmp.is_symlink()
    thing.save(target)
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(["outside", target.name])
    assert target.read_text() != "old" and outside.read_text() == "keep me"


# ------------------------------------------------------------- what a run is
def _tiny(kind: str) -> list[str]:
    if kind == "evolve":
        return ["--quiet", "--set", "ga.population=4", "--set", "ga.generations=2",
                "--set", "fitness.steps=10"]
    return ["--quiet", "--set", "stage2.population=4", "--set", "stage2.generations=2",
            "--set", "stage2.steps=10"]


def test_every_file_a_run_writes_is_known_and_overwrite_removes_them(tmp_path, capsys):
    from patagia.cli.main import main

    s1, s2 = tmp_path / "s1", tmp_path / "s2"
    genome = tmp_path / "g.json"
    assert main(["evolve", "--out", str(s1), *_tiny("evolve")]) == 0
    genome.write_text((s1 / "best.json").read_text())
    assert main(["evolve", "--out", str(s1), "--overwrite", "--init", str(genome),
                 *_tiny("evolve")]) == 0
    assert main(["train", "--creature", str(s1), "--path", "left", "--out", str(s2),
                 *_tiny("train")]) == 0
    assert main(["plot", str(s2)]) == 0
    capsys.readouterr()
    known = set(RUN_FILES) | set(RUN_DIRS) | {LOCK_FILE}
    for run in (s1, s2):
        names = {p.name for p in run.iterdir()}
        assert names <= known, f"{run.name} has files RUN_FILES does not name: {names - known}"
    assert "init.json" in {p.name for p in s1.iterdir()}
    assert {"train.json", "plots"} <= {p.name for p in s2.iterdir()}
    (s2 / "notes.txt").write_text("mine")
    assert not (s1 / LOCK_FILE).exists() and not (s2 / LOCK_FILE).exists()  # given back
    RunDir.create(s2, "stage2", 0, overwrite=True)
    assert sorted(p.name for p in s2.iterdir()) == ["generations", "meta.json", "notes.txt"]
    assert not any((s2 / "generations").iterdir())


def test_generations_are_read_in_numeric_order(tmp_path):
    gens = tmp_path / "generations"
    gens.mkdir()
    for n in (9999, 10000, 2, 10):
        (gens / f"gen_{n:04d}.json").write_text("{}")
    (gens / "gen_0003.json.tmp").write_text("{}")
    (gens / "gen_x.json").write_text("{}")
    assert runs.generation_numbers(tmp_path) == [2, 10, 9999, 10000]


def test_last_population_is_the_checkpoints_ranked(tmp_path):
    from patagia.stages.stage1 import evolve

    cfg = Config()
    cfg.apply_overrides(["ga.population=4", "ga.generations=2", "fitness.steps=10"])
    evolve(cfg, tmp_path / "run", seed=1)
    last = runs.last_population(tmp_path / "run", cfg)
    doc, _ = RunDir(tmp_path / "run").read_checkpoint("stage1")
    assert last.generation == doc["generation"] == 1
    assert last.fitness == sorted(doc["fitness"], reverse=True)
    best = doc["fitness"].index(max(doc["fitness"]))
    assert last.genomes[0].to_dict() == doc["population"][best]
    with pytest.raises(RunDirError, match="no run folder"):
        runs.last_population(tmp_path / "nowhere", cfg)


# ------------------------------------------------------------------ the lock
def test_a_folder_locked_here_is_refused_to_another_process_until_unlocked(tmp_path):
    run = RunDir.create(tmp_path / "run", "stage1", 0, lock=True)
    assert run.locked and (run.path / LOCK_FILE).read_text() == f"{os.getpid()}\n"
    again = RunDir.open(run.path, "stage1", lock=True)  # this process: shared, not refused
    assert again.locked
    try_it = ("import sys; from patagia.runs import RunDir, RunLockedError\n"
              "try:\n    RunDir.open(sys.argv[1], 'stage1', lock=True)\n"
              "except RunLockedError as e:\n    print(e); sys.exit(3)\n")
    other = subprocess.run([sys.executable, "-c", try_it, str(run.path)], capture_output=True,
                           text=True, timeout=120)
    assert other.returncode == 3 and f"in use by process {os.getpid()}" in other.stdout
    again.unlock()
    assert run.locked  # still held: one RunDir let go of it
    run.unlock()
    assert not run.locked and not (run.path / LOCK_FILE).exists()
    other = subprocess.run([sys.executable, "-c", try_it, str(run.path)], capture_output=True,
                           text=True, timeout=120)
    assert other.returncode == 0, other.stdout + other.stderr


def test_a_planted_lock_link_is_refused_not_followed(tmp_path):
    run = RunDir.create(tmp_path / "run", "stage1", 0)
    outside = tmp_path / "outside"
    outside.write_text("keep me")
    (run.path / LOCK_FILE).symlink_to(outside)
    with pytest.raises(RunDirError, match="lock file"):
        run.lock()
    assert outside.read_text() == "keep me"


def _rows(out: Path) -> int:
    try:
        return len((out / "history.csv").read_text().splitlines()) - 1
    except OSError:
        return 0


def test_a_second_process_on_a_running_folder_is_refused_naming_the_holder(tmp_path):
    """evolve holds its folder: --resume and --overwrite from another process
    exit 2 with one line naming its PID and change nothing; once it is killed,
    --resume goes on."""
    out = tmp_path / "run"
    holder = subprocess.Popen([*PATAGIA, "evolve", "--out", str(out), "--quiet", "--seed", "2",
                               "--set", "ga.population=6", "--set", "ga.generations=100000",
                               "--set", "fitness.steps=40"],
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 120
        while _rows(out) < 1:
            assert holder.poll() is None, holder.communicate()[1]
            assert time.monotonic() < deadline, "the first run never finished a generation"
            time.sleep(0.05)
        meta = (out / "meta.json").read_text()
        for flags in (["--resume"], ["--overwrite", "--set", "ga.population=4"]):
            second = subprocess.run([*PATAGIA, "evolve", "--out", str(out), "--quiet", *flags],
                                    capture_output=True, text=True, timeout=120)
            err = second.stderr.strip()
            assert second.returncode == 2, err
            assert err.count("\n") == 0 and f"in use by process {holder.pid}" in err, err
            assert (out / "meta.json").read_text() == meta
            assert (out / "checkpoint.json").exists() and _rows(out) >= 1
    finally:
        holder.send_signal(signal.SIGKILL)
        holder.communicate()
    assert (out / LOCK_FILE).read_text() == f"{holder.pid}\n"  # a stale record, no lock
    done = _rows(out)
    resumed = subprocess.run([*PATAGIA, "evolve", "--out", str(out), "--quiet", "--resume",
                              "--set", f"ga.generations={done + 1}"],
                             capture_output=True, text=True, timeout=300)
    assert resumed.returncode == 0, resumed.stderr
    assert _rows(out) == done + 1 and (out / "best.json").exists()
    assert not (out / LOCK_FILE).exists()  # the resumed run took the stale one over, gave it back


def test_overwrite_removes_a_linked_generations_folder_not_what_it_points_to(tmp_path):
    """--overwrite when generations/ is a symlink: the link goes, the folder it
    points to (outside the run) keeps every file."""
    outside = tmp_path / "outside"
    outside.mkdir()
    (outside / "precious.txt").write_text("keep")
    run = tmp_path / "run"
    RunDir.create(run, "stage1", 0)
    (run / "generations").rmdir()
    (run / "generations").symlink_to(outside)
    RunDir.create(run, "stage1", 0, overwrite=True)
    assert (outside / "precious.txt").read_text() == "keep"
    assert (run / "generations").is_dir() and not (run / "generations").is_symlink()
