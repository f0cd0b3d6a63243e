"""What several commands share: the config a command flies under, and the
creature, brain, path and length of a command that flies one flight."""

from __future__ import annotations

import argparse
from pathlib import Path

from ..errors import UsageError
from ..model.config import Config
from ..model.paths import resolve
from ..runs import load_brain, load_creature_genome, run_stage, trained_config_path
from .keys import refuse_unused


def command_config(args: argparse.Namespace, source: str | None = None) -> Config:
    """--config (or the defaults) with --set on top; for a run folder `source`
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
    if own is None and source:
        own = Path(source) / "config.toml"
    if own is not None and own.is_file() and not getattr(args, "config", None):
        cfg = Config.load(own)
    else:
        cfg = Config.load(args.config) if getattr(args, "config", None) else Config()
    cfg.apply_overrides(getattr(args, "set", None) or [])
    return cfg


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
    default_steps = cfg.stage2.steps if brain else cfg.fitness.steps
    steps = default_steps if args.seconds is None else \
        max(1, round(args.seconds / cfg.sim.control_dt))
    return genome, brain, path, steps
