"""Run folders: everything a run needs to be resumed, viewed or rendered, and
the one place that knows what a run folder holds.

Layout (JSON and CSV only, never pickle):
  meta.json                  format tag, stage ("stage1"/"stage2"/"gait"), seed
  config.toml                the configuration the run uses
  history.csv                one row per finished generation
  generations/gen_NNNN.json  best of each generation (stage 1, gait: genome; stage 2: brain)
  checkpoint.json            the last finished generation (+ checkpoint.prev.json,
                             the one before)
  best.json, best.xml        the best genome (stage 2: brain) and the creature's
                             MJCF, when the run is done
  init.json                  stage 1 started from these genomes (`evolve --init`)
  trim.json                  stage 1: the best creature's trim (model/trim.py), measured
                             when the run is done; stage 2 reads it
  train.json                 stage 2: the creature, the paths, the seed (and the
                             path's waypoints, the start brain)
  validation.json            stage 2 on random paths: the last generations' bests
                             judged on other random paths, and the one kept as best
  gait.json, report.json     a gait search (`patagia gait`): the body and the start
                             gait; the best gait's flight beside its wings locked
  plots/                     `patagia plot RUN`'s figures (made from the run, so
                             --overwrite removes them with it)
  .lock                      while a process runs it: its lock and process id
                             (`RunDir.lock`; left behind only by a killed run)
Every file is written atomically (`patagia.files`). A checkpoint carries a
SHA-256 of its own content, so a truncated or corrupted file is refused and
the previous one is used instead."""

from __future__ import annotations

import csv
import fcntl
import hashlib
import io
import json
import math
import os
import shutil
import threading
import weakref
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

import numpy as np

from .errors import InputError
from .files import TMP, parse_json, write_atomic  # the one reader and writer (drivers too)
from .model.brain import Brain, BrainError
from .model.config import Config
from .model.genome import Genome, GenomeError
from .model.paths import FlightPath, PathError, generation_paths, resolve
from .model.trim import Trim, TrimError

RUN_FORMAT = "patagia.run"
CHECKPOINT_FORMAT = "patagia.checkpoint"
VERSION = 1

# files and folders a run writes (the layout above); --overwrite removes only these
RUN_FILES = ("meta.json", "config.toml", "history.csv", "checkpoint.json",
             "checkpoint.prev.json", "best.json", "best.xml", "init.json", "train.json",
             "trim.json", "validation.json", "gait.json", "report.json")
RUN_DIRS = ("generations", "plots")
LOCK_FILE = ".lock"
# a finished generation's file (gen_NNNN.json, more digits past 9999)
GENERATION_GLOB = "gen_[0-9][0-9][0-9][0-9]*.json"
# columns every history.csv has (readers refuse one without them)
HISTORY_REQUIRED = ("generation", "best", "mean")


class RunDirError(InputError):
    """A run folder that cannot be used as asked (one clear line)."""


class RunLockedError(RunDirError):
    """The run folder is another process's (it holds the folder's lock)."""


def _digest(payload: dict[str, Any]) -> str:
    canon = json.dumps(payload, sort_keys=True, separators=(",", ":"), allow_nan=False)
    return hashlib.sha256(canon.encode()).hexdigest()


# ---------------------------------------------------------------- the folder
@dataclass
class RunDir:
    """One run folder on disk."""

    path: Path
    _hold: Any = field(default=None, init=False, repr=False, compare=False)

    @property
    def checkpoint_path(self) -> Path:
        return self.path / "checkpoint.json"

    @property
    def previous_checkpoint_path(self) -> Path:
        return self.path / "checkpoint.prev.json"

    def generation_path(self, generation: int) -> Path:
        return self.path / "generations" / f"gen_{generation:04d}.json"

    # ------------------------------------------------------------ create/open
    @classmethod
    def create(cls, path: str | Path, stage: str, seed: int, overwrite: bool = False,
               lock: bool = False) -> RunDir:
        """A new run folder; an existing non-empty one is refused unless `overwrite`,
        which removes only the files a run writes. `lock`: take the folder's
        lock (`lock()`) before anything in it changes."""
        p = Path(path)
        if p.exists() and not p.is_dir():
            raise RunDirError(f"{p} exists and is not a folder")
        used = p.is_dir() and any(e.name != LOCK_FILE for e in p.iterdir())
        if used and not overwrite:
            raise RunDirError(f"run folder {p} already exists: pass --resume to continue "
                              "it or --overwrite to start again")
        p.mkdir(parents=True, exist_ok=True)
        run = cls(p)
        if lock:
            run.lock()
        if used:
            for name in RUN_FILES:
                (p / name).unlink(missing_ok=True)
                (p / f"{name}{TMP}").unlink(missing_ok=True)
            for name in RUN_DIRS:
                d = p / name
                if d.is_symlink() or (d.exists() and not d.is_dir()):
                    d.unlink()  # a link in the run's place: remove the link, never its target
                elif d.is_dir():
                    shutil.rmtree(d)
        (p / "generations").mkdir(exist_ok=True)
        write_atomic(p / "meta.json", json.dumps(
            {"format": RUN_FORMAT, "version": VERSION, "stage": stage, "seed": seed},
            indent=1) + "\n")
        return run

    @classmethod
    def open(cls, path: str | Path, stage: str, lock: bool = False) -> RunDir:
        """An existing run folder of `stage` (refuses other stages' folders);
        `lock`: take its lock (`lock()`) first thing after that check."""
        p = Path(path)
        if not p.is_dir():
            raise RunDirError(f"no run folder {p} to resume")
        run = cls(p)
        meta = run.meta()
        if meta.get("stage") != stage:
            raise RunDirError(f"{p} is a {meta.get('stage')!s} run folder, not {stage}")
        if lock:
            run.lock()
        (p / "generations").mkdir(exist_ok=True)
        return run

    # ------------------------------------------------------------------ lock
    def lock(self) -> None:
        """Make the folder this process's: an exclusive fcntl.flock on its
        .lock file (which names this process's id), held until `unlock()`, the
        RunDir is dropped, or the process ends (a kill included: the system
        gives the flock back, and the stale .lock is taken over). Another
        process asking for it is refused with RunLockedError naming the
        holder; within this process the lock is shared (taking it again is a
        no-op). Giving it back removes .lock."""
        if self._hold is None or not self._hold.alive:
            self._hold = weakref.finalize(self, _release, _acquire(self.path))

    def unlock(self) -> None:
        """Give the folder's lock back (nothing when it is not held)."""
        if self._hold is not None:
            self._hold()

    @property
    def locked(self) -> bool:
        return self._hold is not None and self._hold.alive

    def meta(self) -> dict[str, Any]:
        f = self.path / "meta.json"
        try:
            meta = parse_json(f.read_text(), str(f), RunDirError)
        except FileNotFoundError:
            raise RunDirError(f"{self.path} is not a run folder (no meta.json)") from None
        except RunDirError:
            raise
        except (OSError, ValueError) as e:
            raise RunDirError(f"{f} is unreadable: {e}") from None
        if not isinstance(meta, dict) or meta.get("format") != RUN_FORMAT:
            raise RunDirError(f"{f}: expected format {RUN_FORMAT!r}")
        if meta.get("version") != VERSION:
            raise RunDirError(f"{f}: version {meta.get('version')!r}, expected {VERSION}")
        if not isinstance(meta.get("stage"), str):
            raise RunDirError(f"{f}: stage must be a string, got {meta.get('stage')!r}")
        if not _is_int(meta.get("seed")) or meta["seed"] < 0:
            raise RunDirError(f"{f}: seed must be an integer >= 0, got {meta.get('seed')!r}")
        return meta

    # ------------------------------------------------------------ checkpoints
    def write_checkpoint(self, stage: str, state: dict[str, Any]) -> None:
        """Atomically make `state` the newest checkpoint, keeping the previous one."""
        payload = {"format": CHECKPOINT_FORMAT, "version": VERSION, "stage": stage, **state}
        doc = {**payload, "sha256": _digest(payload)}
        text = json.dumps(doc, separators=(",", ":"), allow_nan=False) + "\n"
        write_atomic(self.checkpoint_path, text, keep_previous=self.previous_checkpoint_path)

    def has_started(self) -> bool:
        """Whether the run got past its first generation's start: a checkpoint
        file (even one that cannot be read) or a finished generation past 0.
        A folder without (a run killed during generation 0) restarts its first
        generation on resume: the seed fixes it, so the result is the same."""
        checkpoints = (self.checkpoint_path, self.previous_checkpoint_path)
        return any(os.path.lexists(f) for f in checkpoints) or \
            any(n > 0 for n in generation_numbers(self.path))

    def resume_checkpoint(self, stage: str) -> tuple[dict[str, Any] | None, list[str]]:
        """`read_checkpoint`, or (None, []) for a run that has not started
        (`has_started`): resume it from generation 0."""
        if not self.has_started():
            return None, []
        return self.read_checkpoint(stage)

    def read_checkpoint(self, stage: str) -> tuple[dict[str, Any], list[str]]:
        """The newest valid checkpoint and warnings about any refused on the way."""
        warnings: list[str] = []
        for f in (self.checkpoint_path, self.previous_checkpoint_path):
            if not f.exists():
                continue
            try:
                return load_checkpoint(f, stage), warnings
            except RunDirError as e:
                warnings.append(str(e))
        if warnings:
            raise RunDirError("no usable checkpoint: " + "; ".join(warnings))
        raise RunDirError(f"{self.path} has no checkpoint to resume from")

    # -------------------------------------------------------------- history
    def write_history(self, columns: list[str], rows: list[dict[str, Any]]) -> None:
        buf = io.StringIO()
        w = csv.DictWriter(buf, fieldnames=columns, lineterminator="\n")
        w.writeheader()
        for row in rows:
            w.writerow({k: _csv_value(row[k]) for k in columns})
        write_atomic(self.path / "history.csv", buf.getvalue())

    def read_history(self) -> list[dict[str, str]]:
        with open(self.path / "history.csv", newline="") as f:
            return list(csv.DictReader(f))


# ------------------------------------------------------------------ the lock
@dataclass
class _Hold:
    """This process's hold on one folder's lock: the open .lock file (its
    flock is the lock) and how many RunDirs share it."""

    path: Path
    file: IO[str]
    users: int


_HELD: dict[tuple[int, int], _Hold] = {}  # by the folder's (device, inode)
_HELD_GUARD = threading.Lock()


def _acquire(folder: Path) -> tuple[int, int]:
    st = os.stat(folder)
    key = (st.st_dev, st.st_ino)
    path = folder / LOCK_FILE
    with _HELD_GUARD:
        hold = _HELD.get(key)
        if hold is not None:
            hold.users += 1
            return key
        while True:
            f = _open_lock_file(path)
            try:
                fcntl.flock(f.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                holder = f.read().strip()
                f.close()
                who = f"process {holder}" if holder.isdigit() else "another process"
                raise RunLockedError(f"run folder {folder} is in use by {who} (a patagia "
                                     "evolve or train): wait for it to end or stop it") from None
            except OSError:
                f.close()
                raise
            if _same_file(path, f):
                break
            f.close()  # the last holder removed it between our open and our lock: again
        f.seek(0)
        f.truncate()
        f.write(f"{os.getpid()}\n")
        f.flush()
        _HELD[key] = _Hold(path, f, 1)
        return key


def _open_lock_file(path: Path) -> IO[str]:
    flags = os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW | os.O_CLOEXEC
    try:
        fd = os.open(path, flags, 0o666)
    except OSError as e:
        raise RunDirError(f"cannot use the lock file {path}: {e.strerror or e}") from None
    return os.fdopen(fd, "r+", encoding="utf-8")


def _same_file(path: Path, f: IO[str]) -> bool:
    try:
        a = os.stat(path, follow_symlinks=False)
    except FileNotFoundError:
        return False
    b = os.fstat(f.fileno())
    return (a.st_dev, a.st_ino) == (b.st_dev, b.st_ino)


def _release(key: tuple[int, int]) -> None:
    with _HELD_GUARD:
        hold = _HELD.get(key)
        if hold is None:
            return
        hold.users -= 1
        if hold.users == 0:
            del _HELD[key]
            # removed while still held, so the folder is left as it was; a process that
            # opened it meanwhile sees it gone once it has the flock, and opens a new one
            if _same_file(hold.path, hold.file):
                hold.path.unlink(missing_ok=True)
            hold.file.close()  # closing the file gives the flock back


def _csv_value(v: Any) -> Any:
    return repr(v) if isinstance(v, float) else v


def load_checkpoint(path: Path, stage: str) -> dict[str, Any]:
    """One checkpoint file, checked (format, stage, checksum); RunDirError if not usable."""
    try:
        text = path.read_text()
    except OSError as e:
        raise RunDirError(f"checkpoint {path} is unreadable: {e.strerror or e}") from None
    except UnicodeDecodeError:
        raise RunDirError(f"checkpoint {path} is corrupted (not UTF-8 text)") from None
    try:
        doc = parse_json(text, f"checkpoint {path}", RunDirError,
                         invalid="is truncated or corrupted (not valid JSON)")
    except RunDirError:
        raise
    except ValueError:
        raise RunDirError(f"checkpoint {path} is truncated or corrupted (not valid JSON)") \
            from None
    if not isinstance(doc, dict) or doc.get("format") != CHECKPOINT_FORMAT:
        raise RunDirError(f"checkpoint {path}: expected format {CHECKPOINT_FORMAT!r}")
    if doc.get("version") != VERSION:
        raise RunDirError(f"checkpoint {path}: version {doc.get('version')!r}, "
                          f"expected {VERSION}")
    digest = doc.pop("sha256", None)
    if digest != _digest(doc):
        raise RunDirError(f"checkpoint {path} is corrupted (checksum mismatch)")
    if doc.get("stage") != stage:
        raise RunDirError(f"checkpoint {path} belongs to {doc.get('stage')!s}, not {stage}")
    return doc


def trained_config_path(brain: str) -> Path | None:
    """config.toml of the stage-2 run a brain comes from (None: not from a run)."""
    p = Path(brain)
    folder = p if p.is_dir() else p.parent
    if folder.name == "generations":
        folder = folder.parent
    own = folder / "config.toml"
    return own if own.is_file() and (folder / "train.json").is_file() else None


def write_trim(folder: Path, trim: Trim) -> None:
    """trim.json of a stage-1 run folder."""
    write_atomic(folder / "trim.json", json.dumps(trim.to_dict(), indent=1) + "\n")


def read_trim(folder: Path) -> Trim | None:
    """The trim a stage-1 run folder recorded (None: no trim.json, a run made
    before trims were recorded or one still running); RunDirError when it is
    not a trim."""
    path = folder / "trim.json"
    if not path.is_file():
        return None
    try:
        return Trim.from_dict(parse_json(path.read_text(), str(path), RunDirError), str(path))
    except TrimError as e:
        raise RunDirError(str(e)) from None
    except (OSError, UnicodeDecodeError) as e:
        raise RunDirError(f"{path} is unreadable: {e}") from None


def generation_numbers(folder: Path) -> list[int]:
    """The finished generations of a run folder, in order (those with a file in generations/)."""
    return sorted(int(f.stem.split("_")[1]) for f in (folder / "generations").glob(GENERATION_GLOB))


def _best_file(folder: Path) -> Path | None:
    """best.json, or while the run goes on its last finished generation's file."""
    if (folder / "best.json").exists():
        return folder / "best.json"
    numbers = generation_numbers(folder)
    return RunDir(folder).generation_path(numbers[-1]) if numbers else None


def load_creature_genome(source: str, cfg: Config) -> Genome:
    """A genome file, or a run folder (its best genome)."""
    p = Path(source)
    if p.is_dir():
        best = _best_file(p)
        if best is None:
            raise RunDirError(f"run folder {source} has no best.json and no finished "
                              "generation")
        return Genome.load(best, cfg.genome)
    if not p.exists():
        raise RunDirError(f"no such genome file or run folder: {source}")
    return Genome.load(p, cfg.genome)


def load_brain(source: str, cfg: Config) -> Brain:
    """A brain file, or a stage-2 run folder (its best, or its newest generation's)."""
    p = Path(source)
    if p.is_dir():
        f = _best_file(p)
        if f is None:
            raise BrainError(f"run folder {source} has no trained brain yet")
        return Brain.load(f, cfg.genome)
    if not p.exists():
        raise BrainError(f"no such brain file or run folder: {source}")
    return Brain.load(p, cfg.genome)


def brain_config(source: str, cfg: Config) -> Config | None:
    """The config a brain file (or a stage-2 run folder's best) carries: the
    one it was trained with (None: a brain without one)."""
    brain = load_brain(source, cfg)
    if brain.config is None:
        return None
    return Config.from_dict(brain.config, where=f"{source}: config")


def read_history(path: Path) -> dict[str, np.ndarray]:
    """history.csv as numeric columns; missing required columns are an error."""
    try:
        with open(path, newline="", encoding="utf-8") as f:
            rows = list(csv.DictReader(f))
    except OSError as e:
        raise RunDirError(f"cannot read {path}: {e.strerror or e}") from None
    except UnicodeDecodeError:
        raise RunDirError(f"{path} is corrupted (not UTF-8 text)") from None
    except csv.Error as e:
        raise RunDirError(f"{path} is not a readable CSV file: {e}") from None
    if not rows:
        raise RunDirError(f"{path} has no generations yet")
    header = list(rows[0].keys())
    missing = [c for c in HISTORY_REQUIRED if c not in header]
    if missing:
        raise RunDirError(f"{path}: missing column(s) {', '.join(missing)}; expected "
                         f"{', '.join(HISTORY_REQUIRED)}")
    out: dict[str, np.ndarray] = {}
    for c in header:
        try:
            out[c] = np.array([float(r[c]) for r in rows])
        except (TypeError, ValueError):
            if c in HISTORY_REQUIRED:
                raise RunDirError(f"{path}: column {c} has a non-number") from None
    return out


def run_stage(folder: Path) -> str | None:
    """The stage a run folder's meta.json names (None: no meta.json, not a run
    folder); RunDirError when its meta.json is not valid (`RunDir.meta`)."""
    if not os.path.lexists(folder / "meta.json"):
        return None
    return RunDir(folder).meta()["stage"]


def read_train_meta(folder: Path) -> dict[str, Any]:
    """train.json of a stage-2 run folder: the creature (genome), the training
    paths (spec) and the seed, and when written the path (name, waypoints) and
    the start brain's weights (init)."""
    path = folder / "train.json"
    try:
        meta = parse_json(path.read_text(), str(path), RunDirError)
    except FileNotFoundError:
        raise RunDirError(f"{folder} is not a stage-2 run folder (no train.json)") from None
    except RunDirError:
        raise
    except (OSError, UnicodeDecodeError, ValueError) as e:
        raise RunDirError(f"{path} is unreadable: {e}") from None
    if not isinstance(meta, dict) or not {"genome", "paths", "seed"} <= meta.keys():
        raise RunDirError(f"{path}: expected an object with genome, paths and seed")
    if not _is_int(meta["seed"]) or meta["seed"] < 0 or not isinstance(meta["paths"], str):
        raise RunDirError(f"{path}: seed must be an integer >= 0 and paths a string")
    if not isinstance(meta["genome"], dict):
        raise RunDirError(f"{path}: genome must be an object (a genome)")
    if "optimizer" in meta and not isinstance(meta["optimizer"], str):
        raise RunDirError(f"{path}: optimizer must be a string")
    if "path" in meta:
        p = meta["path"]
        if not isinstance(p, dict) or not isinstance(p.get("name"), str) or \
                not isinstance(p.get("waypoints"), list):
            raise RunDirError(f"{path}: path must be an object with a name and waypoints")
        if not all(isinstance(q, list) and len(q) == 3 and all(_is_number(c) for c in q)
                   for q in p["waypoints"]):
            raise RunDirError(f"{path}: the path's waypoints must be a list of [x, y, z]")
        try:
            FlightPath(p["name"], np.array(p["waypoints"], dtype=np.float64).reshape(-1, 3))
        except PathError as e:
            raise RunDirError(f"{path}: {e}") from None
    if "init" in meta and not (isinstance(meta["init"], list) and all(
            _is_number(x) and math.isfinite(x) for x in meta["init"])):
        raise RunDirError(f"{path}: init must be a list of finite numbers (the start "
                          "brain's weights)")
    return meta


def _is_int(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _is_number(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool)


def check_rng_state(state: Any, where: Path) -> dict[str, Any]:
    """A checkpoint's numpy bit-generator state, checked by setting it on a
    fresh generator of its kind; RunDirError if numpy refuses it."""
    try:
        if not isinstance(state, dict):
            raise TypeError("not an object")
        np.random.default_rng().bit_generator.state = state
    except (KeyError, TypeError, ValueError, OverflowError, AttributeError) as e:
        raise RunDirError(f"checkpoint in {where}: the random generator's state is not "
                          f"usable ({e})") from None
    return state


def trained_path(folder: Path, cfg: Config) -> FlightPath:
    """The path a stage-2 run folder trained on: train.json's waypoints; for
    --paths random:K the first random path of the generation its best brain
    comes from (the last finished one while no best.json is written)."""
    try:
        meta = read_train_meta(folder)
        if "path" in meta:
            return FlightPath(str(meta["path"]["name"]), np.array(meta["path"]["waypoints"]))
        spec, seed = meta["paths"], meta["seed"]
        if not spec.startswith("random:"):
            return resolve(spec, cfg.stage2.path_glide_ratio)
    except (RunDirError, PathError, KeyError, TypeError, ValueError) as e:
        raise RunDirError(f"run folder {folder}: no usable training path in train.json "
                          f"({e}); pass --path") from None
    if (folder / "best.json").exists():
        best = read_history(folder / "history.csv")["best"]
        g = len(best) - 1 - int(np.argmin(best[::-1]))  # the trainer keeps the later of ties
    else:
        numbers = generation_numbers(folder)
        g = numbers[-1] if numbers else 0
    p = generation_paths(spec, cfg, seed, g)[0]
    return FlightPath(f"{spec}, generation {g}", p.waypoints)


@dataclass
class Population:
    """A stage-1 run's last finished generation, as its checkpoint keeps it."""

    generation: int
    genomes: list[Genome]  # fittest first (ties: in population order)
    fitness: list[float]   # of each, in that order


def last_population(folder: Path, cfg: Config) -> Population:
    """The population of a stage-1 run folder's newest usable checkpoint,
    ranked; RunDirError when there is none or it does not fit `cfg`."""
    doc, _ = RunDir.open(folder, "stage1").read_checkpoint("stage1")
    try:
        genomes = [Genome.from_dict(g, cfg.genome) for g in doc["population"]]
        fitness = [float(f) for f in doc["fitness"]]
        generation = int(doc["generation"])
    except (GenomeError, KeyError, TypeError, ValueError) as e:
        raise RunDirError(f"checkpoint in {folder} does not match this config: {e}") from None
    if len(fitness) != len(genomes):
        raise RunDirError(f"checkpoint in {folder} is inconsistent (population and fitness "
                          "lengths disagree)")
    order = sorted(range(len(genomes)), key=lambda k: (-fitness[k], k))
    return Population(generation, [genomes[k] for k in order], [fitness[k] for k in order])



