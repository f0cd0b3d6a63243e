"""What several commands share: the config a command flies under, and the
creature, brain, path and length of a command that flies one flight."""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Callable
from pathlib import Path

from ..errors import UsageError
from ..model.config import PRESET_NAMES, Config, preset
from ..model.paths import resolve
from ..runs import (
    brain_config,
    load_brain,
    load_creature_genome,
    run_stage,
    trained_config_path,
)
from .keys import command_of, refuse_unused


def command_config(args: argparse.Namespace, source: str | None = None) -> Config:
    """The command's preset (`--preset`, default `patagia`: model/config.py
    PRESETS), then --config, then --set on top; for a run folder `source`
    without --config, the run's own config.toml, so it flies as it evolved.
    A --brain from a stage-2 run (its folder or a file in it) brings that run's
    config.toml instead: the network's inputs (stage2.gyro, the input scales),
    the start and the paths' glide slope are then as the brain was trained.
    A --set of a key the command does not read is refused (cli/keys.py); a
    stage-2 run folder `source` flies its brain."""
    brain = getattr(args, "brain", None)
    refuse_unused(args, brain=bool(brain) or (
        source is not None and run_stage(Path(source)) == "stage2"))
    own = trained_config_path(brain) if brain else None
    carried = brain_config(brain, Config()) if brain and own is None else None
    if own is None and source:
        own = Path(source) / "config.toml"
    base = preset(getattr(args, "preset", None) or "patagia", command_of(args))
    if getattr(args, "config", None):
        cfg = Config.load(args.config, base)
    elif carried is not None:
        cfg = carried
    elif own is not None and own.is_file():
        cfg = Config.load(own)
    else:
        cfg = base
    cfg.apply_overrides(getattr(args, "set", None) or [])
    return cfg


def add_preset(p: argparse.ArgumentParser, what: str) -> None:
    """--preset: the settings a command starts from (model/config.py PRESETS)."""
    p.add_argument("--preset", choices=PRESET_NAMES, default=None,
                   help=f"patagia (default): {what}; paper: the paper's Table 1 alone")


def add_run_arguments(p: argparse.ArgumentParser, what: str) -> None:
    """The flags of a command that writes a run folder (evolve, gait): --seed,
    --workers, --out and --resume or --overwrite, --quiet; `what` names the
    run in --resume's help."""
    p.add_argument("--seed", type=SEED, default=None, help="random seed (default 0)")
    p.add_argument("--workers", type=WORKERS, default=1, help="flight threads (results do not "
                   "depend on it)")
    p.add_argument("--out", required=True, metavar="DIR", help="run folder")
    mode = p.add_mutually_exclusive_group()
    mode.add_argument("--resume", action="store_true",
                      help=f"continue the {what} in DIR from its last finished generation")
    mode.add_argument("--overwrite", action="store_true",
                      help="replace the run in DIR (removes only run files)")
    p.add_argument("--quiet", action="store_true", help="no progress output")


def resumed_config(args: argparse.Namespace, out: Path, seed: int,
                   resumable: tuple[str, ...]) -> Config:
    """The config a `--resume` of the run in `out` (of seed `seed`) goes on
    with: its config.toml, with the --set items that change only `resumable`
    keys; a --seed other than the run's, or a --set of another key that would
    change the run, is refused (one line)."""
    if args.seed is not None and args.seed != seed:
        raise UsageError(f"--seed {args.seed}: the run in {out} uses seed {seed}")
    refuse_unused(args)
    cfg = Config.load(out / "config.toml")
    for item, key, saved in cfg.changes(args.set or []):
        if key not in resumable:
            raise UsageError(f"--set {item!r}: the run has {key} = {saved!r}, and only "
                             f"{', '.join(resumable)} can change on --resume")
    cfg.apply_overrides(args.set or [])
    return cfg


def given_keys(args: argparse.Namespace) -> set[str]:
    """The config keys this command line gives itself: its --set items' and every
    key of its --config file (what a setting derived from the creature leaves)."""
    keys = {item.partition("=")[0].strip() for item in getattr(args, "set", None) or []}
    if getattr(args, "config", None):
        keys |= _read_config_keys(args.config)
    return keys


def _read_config_keys(path: str) -> set[str]:
    from ..files import read_toml
    from ..model.config import ConfigError

    doc = read_toml(Path(path), "config", ConfigError)
    return {f"{sec}.{k}" for sec, table in doc.items() if isinstance(table, dict)
            for k in table}


def examples(*lines: str) -> dict[str, object]:
    """add_parser keywords for a --help epilog of example command lines
    (tests/test_cli.py parses each one and checks its --set keys)."""
    return {"epilog": "examples:\n" + "\n".join(f"  {line}" for line in lines),
            "formatter_class": argparse.RawDescriptionHelpFormatter}


def flight_request(args: argparse.Namespace, cfg: Config):
    """(genome, brain, path, steps) of a command that flies one creature: the
    positional genome or run folder, optional --brain with --path, --seconds."""
    genome = load_creature_genome(args.genome, cfg)
    brain = path = None
    if getattr(args, "brain", None) or getattr(args, "path", None):
        if not (args.brain and args.path):
            raise UsageError("--brain and --path go together")
        brain = load_brain(args.brain, cfg)
        if brain.genome.to_dict() != genome.to_dict():
            raise UsageError(f"brain {args.brain} was trained for another creature than "
                             f"{args.genome}")
        path = resolve(args.path, cfg.stage2.path_glide_ratio)
    return genome, brain, path, flight_steps(args.seconds, cfg, brain is not None)


def flight_steps(seconds: float | None, cfg: Config, with_brain: bool) -> int:
    """Control steps of a --seconds flight (None: the config's steps); at most
    MAX_STEPS, as the config's own step counts."""
    if seconds is None:
        return cfg.stage2.steps if with_brain else cfg.fitness.steps
    steps = max(1, round(seconds / cfg.sim.control_dt))
    if steps > MAX_STEPS:
        raise UsageError(f"--seconds {seconds:g}: {steps} steps of sim.control_dt = "
                         f"{cfg.sim.control_dt:g} s, expected at most {MAX_STEPS}")
    return steps


# ------------------------------------------------------------- numeric flags
# Every numeric flag has a range, checked as argparse parses it (docs/model.md,
# "Input limits"): a value outside is one line and exit 2 before anything runs.
MAX_SEED = 2**63 - 1
MAX_STEPS = 10**7  # as fitness.steps and stage2.steps
MAX_SECONDS = 1e5  # a flight of 2 * 10^6 control steps: hours to fly, GBs to record
MAX_WORKERS = 256
MAX_RANDOM_PATHS = 100


class Parser(argparse.ArgumentParser):
    """argparse whose usage errors are one line on stderr ("patagia: ..."), exit 2."""

    def error(self, message: str):  # noqa: D102 (argparse's hook)
        command = " ".join(self.prog.split()[1:])
        where = f"{command}: " if command else ""
        print(f"patagia: {where}{message} (see --help)", file=sys.stderr)
        raise SystemExit(2)


def int_in(lo: int, hi: int) -> Callable[[str], int]:
    """An argparse `type=`: an integer from `lo` to `hi`."""
    def parse(text: str) -> int:
        try:
            v = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r}: expected an integer") from None
        if not lo <= v <= hi:
            raise argparse.ArgumentTypeError(f"{text}: expected an integer from {lo} to {hi}")
        return v

    parse.__name__ = "integer"
    return parse


def float_in(lo: float, hi: float, above: bool = False) -> Callable[[str], float]:
    """An argparse `type=`: a finite number in [lo, hi] (`above`: in (lo, hi])."""
    def parse(text: str) -> float:
        try:
            v = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r}: expected a number") from None
        low_ok = v > lo if above else v >= lo
        if not (math.isfinite(v) and low_ok and v <= hi):
            span = f"{'(' if above else '['}{lo:g}, {hi:g}]"
            raise argparse.ArgumentTypeError(f"{text}: expected a number in {span}")
        return v

    parse.__name__ = "number"
    return parse


SEED = int_in(0, MAX_SEED)
WORKERS = int_in(1, MAX_WORKERS)
SECONDS = float_in(0.0, MAX_SECONDS, above=True)


def paths_spec(text: str) -> str:
    """An argparse `type=` for --paths: random:K, K from 1 to MAX_RANDOM_PATHS."""
    head, colon, tail = text.partition(":")
    if head != "random" or not colon or not tail.isdigit() \
            or not 1 <= int(tail) <= MAX_RANDOM_PATHS:
        raise argparse.ArgumentTypeError(f"{text}: expected random:K with K from 1 to "
                                         f"{MAX_RANDOM_PATHS}")
    return text


# ------------------------------------------------------------------- outputs
def output_error(flag: str, path: str | Path, e: OSError) -> UsageError:
    """One line for an output `flag` PATH that could not be written."""
    return UsageError(f"{flag} {path}: cannot write: {e.strerror or e}")


def check_output_file(flag: str, path: str | Path) -> None:
    """Refuse, before any work, an output file whose folder is missing or that
    names a folder."""
    p = Path(path)
    if p.is_dir():
        raise UsageError(f"{flag} {path}: is a folder, expected a file name")
    if not p.parent.is_dir():
        raise UsageError(f"{flag} {path}: folder {p.parent} does not exist")


def check_run_folder(flag: str, path: str | Path) -> None:
    """Refuse a run folder that is a link to nowhere (dangling, or a loop) or a file."""
    p = Path(path)
    if p.is_symlink() and not p.is_dir():
        raise UsageError(f"{flag} {path}: a link to no folder (dangling, or a loop)")
    if p.exists() and not p.is_dir():
        raise UsageError(f"{flag} {path}: is a file, expected a run folder")
