"""Run folders: everything a run needs to be resumed, viewed or rendered.

Layout (JSON and CSV only, never pickle):
  meta.json                  format tag, stage ("stage1"/"stage2"), seed
  config.toml                the configuration the run uses
  history.csv                one row per finished generation
  generations/gen_NNNN.json  best genome of each generation
  checkpoint.json            the last finished generation (+ checkpoint.prev.json,
                             the one before), written atomically
  best.json, best.xml        the best genome and its MJCF, when the run is done
  init.json                  stage 1 started from these genomes (`evolve --init`)
A checkpoint carries a SHA-256 of its own content, so a truncated or
corrupted file is refused and the previous one is used instead."""

from __future__ import annotations

import csv
import hashlib
import io
import json
import os
import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .errors import InputError
from .model.brain import Brain, BrainError
from .model.config import Config
from .model.genome import Genome
from .model.paths import FlightPath, PathError, generation_paths, resolve

RUN_FORMAT = "patagia.run"
CHECKPOINT_FORMAT = "patagia.checkpoint"
VERSION = 1

# files and folders a run writes; --overwrite removes only these
RUN_FILES = ("meta.json", "config.toml", "history.csv", "checkpoint.json",
             "checkpoint.prev.json", "best.json", "best.xml", "init.json", "train.json")
RUN_DIRS = ("generations",)
# columns every history.csv has (readers refuse one without them)
HISTORY_REQUIRED = ("generation", "best", "mean")


class RunDirError(InputError):
    """A run folder that cannot be used as asked (one clear line)."""


# ------------------------------------------------------------ atomic write
def write_atomic(path: Path, text: str) -> None:
    """Write `text` to `path` so a crash leaves the old file or the new one, never a mix."""
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "w") as f:
        f.write(text)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)
    _fsync_dir(path.parent)


def _fsync_dir(folder: Path) -> None:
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


def _digest(payload: dict[str, Any]) -> str:
    canon = json.dumps(payload, sort_keys=True, separators=(",", ":"), allow_nan=False)
    return hashlib.sha256(canon.encode()).hexdigest()


# ---------------------------------------------------------------- the folder
@dataclass
class RunDir:
    """One run folder on disk."""

    path: Path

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
    def create(cls, path: str | Path, stage: str, seed: int, overwrite: bool = False) -> RunDir:
        """A new run folder; an existing non-empty one is refused unless `overwrite`,
        which removes only the files a run writes."""
        p = Path(path)
        if p.exists() and not p.is_dir():
            raise RunDirError(f"{p} exists and is not a folder")
        if p.is_dir() and any(p.iterdir()):
            if not overwrite:
                raise RunDirError(f"run folder {p} already exists: pass --resume to continue "
                                  "it or --overwrite to start again")
            for name in RUN_FILES:
                (p / name).unlink(missing_ok=True)
                (p / f"{name}.tmp").unlink(missing_ok=True)
            for name in RUN_DIRS:
                if (p / name).is_dir():
                    shutil.rmtree(p / name)
        (p / "generations").mkdir(parents=True, exist_ok=True)
        run = cls(p)
        write_atomic(p / "meta.json", json.dumps(
            {"format": RUN_FORMAT, "version": VERSION, "stage": stage, "seed": seed},
            indent=1) + "\n")
        return run

    @classmethod
    def open(cls, path: str | Path, stage: str) -> RunDir:
        """An existing run folder of `stage` (refuses other stages' folders)."""
        p = Path(path)
        if not p.is_dir():
            raise RunDirError(f"no run folder {p} to resume")
        meta = cls(p).meta()
        if meta.get("stage") != stage:
            raise RunDirError(f"{p} is a {meta.get('stage')!s} run folder, not {stage}")
        (p / "generations").mkdir(exist_ok=True)
        return cls(p)

    def meta(self) -> dict[str, Any]:
        f = self.path / "meta.json"
        try:
            meta = json.loads(f.read_text())
        except FileNotFoundError:
            raise RunDirError(f"{self.path} is not a run folder (no meta.json)") from None
        except (OSError, ValueError) as e:
            raise RunDirError(f"{f} is unreadable: {e}") from None
        if not isinstance(meta, dict) or meta.get("format") != RUN_FORMAT:
            raise RunDirError(f"{f}: expected format {RUN_FORMAT!r}")
        if meta.get("version") != VERSION:
            raise RunDirError(f"{f}: version {meta.get('version')!r}, expected {VERSION}")
        return meta

    # ------------------------------------------------------------ checkpoints
    def write_checkpoint(self, stage: str, state: dict[str, Any]) -> None:
        """Atomically make `state` the newest checkpoint, keeping the previous one."""
        payload = {"format": CHECKPOINT_FORMAT, "version": VERSION, "stage": stage, **state}
        doc = {**payload, "sha256": _digest(payload)}
        text = json.dumps(doc, separators=(",", ":"), allow_nan=False) + "\n"
        tmp = self.path / "checkpoint.json.tmp"
        with open(tmp, "w") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
        if self.checkpoint_path.exists():
            os.replace(self.checkpoint_path, self.previous_checkpoint_path)
        os.replace(tmp, self.checkpoint_path)
        _fsync_dir(self.path)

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
        doc = json.loads(text)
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


def load_creature_genome(source: str, cfg: Config) -> Genome:
    """A genome file, or a run folder (its best genome)."""
    p = Path(source)
    if p.is_dir():
        best = p / "best.json"
        if not best.exists():  # a run still in progress: its last finished generation's best
            finished = sorted((p / "generations").glob("gen_[0-9][0-9][0-9][0-9]*.json"))
            if not finished:
                raise RunDirError(f"run folder {source} has no best.json and no finished "
                                 "generation")
            best = finished[-1]
        return Genome.load(best, cfg.genome)
    if not p.exists():
        raise RunDirError(f"no such genome file or run folder: {source}")
    return Genome.load(p, cfg.genome)


def load_brain(source: str, cfg: Config) -> Brain:
    """A brain file, or a stage-2 run folder (its best, or its newest generation's)."""
    p = Path(source)
    if p.is_dir():
        f = p / "best.json"
        if not f.exists():
            gens = sorted((p / "generations").glob("gen_*.json"))
            if not gens:
                raise BrainError(f"run folder {source} has no trained brain yet")
            f = gens[-1]
        return Brain.load(f, cfg.genome)
    if not p.exists():
        raise BrainError(f"no such brain file or run folder: {source}")
    return Brain.load(p, cfg.genome)


def read_history(path: Path) -> dict[str, np.ndarray]:
    """history.csv as numeric columns; missing required columns are an error."""
    try:
        with open(path, newline="") as f:
            rows = list(csv.DictReader(f))
    except OSError as e:
        raise RunDirError(f"cannot read {path}: {e.strerror or e}") from None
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
    """The stage a run folder's meta.json names (None: no readable meta.json)."""
    try:
        stage = json.loads((folder / "meta.json").read_text()).get("stage")
    except (OSError, ValueError, AttributeError):
        return None
    return stage if isinstance(stage, str) else None


def trained_path(folder: Path, cfg: Config) -> FlightPath:
    """The path a stage-2 run folder trained on: train.json's waypoints; for
    --paths random:K the first random path of the generation its best brain
    comes from (the last finished one while no best.json is written)."""
    try:
        meta = json.loads((folder / "train.json").read_text())
        if "path" in meta:
            return FlightPath(str(meta["path"]["name"]), np.array(meta["path"]["waypoints"]))
        spec, seed = str(meta["paths"]), int(meta["seed"])
    except (OSError, ValueError, KeyError, TypeError, PathError) as e:
        raise RunDirError(f"run folder {folder}: no usable training path in train.json "
                         f"({e}); pass --path") from None
    if not spec.startswith("random:"):
        return resolve(spec, cfg.stage2.path_glide_ratio)
    if (folder / "best.json").exists():
        best = read_history(folder / "history.csv")["best"]
        g = len(best) - 1 - int(np.argmin(best[::-1]))  # the trainer keeps the later of ties
    else:
        gens = sorted((folder / "generations").glob("gen_[0-9][0-9][0-9][0-9]*.json"))
        g = int(gens[-1].stem.split("_")[1]) if gens else 0
    p = generation_paths(spec, cfg, seed, g)[0]
    return FlightPath(f"{spec}, generation {g}", p.waypoints)



