"""The config keys each command reads, in one table, so that a `--set` of a key
the command does not use is refused with one line naming the keys it does use,
instead of quietly changing nothing (a `train --set ga.population=60` once ran
the default 200 x 300: stage 2 reads stage2.population). A `--config FILE` may
hold every section: one file serves several commands; only `--set` is checked.

What each flight reads (checked in the code, not guessed):
- developing a genome (sim/develop.py) and checking it against the ranges
  (model/genome.py): every genome key but tail_twist, servo.*, sim.substep,
  sim.gravity, sim.controller, aero.film_subdivisions (an exported MJCF: no
  sim.controller, which the core reads);
- the C++ episode (sim/episode.py `episode_settings`): aero.*, sim.*, and
  fitness.steps when no length is given, fitness.ka/kb/kc (eq. 11, the
  `fitness` a flight reports), fitness.cull_fraction with a cull threshold
  (stage 1 only). It passes the stage2 keys and genome.tail_twist for every
  flight, but cpp/episode.cc reads them only with a brain on a path;
- a brain's flight: every stage2 key. Only some change the flight (its length,
  the target point, the input scales, the path's slope, eq. 12-13), but a brain
  outside its run is flown with the `--set` keys it was trained with
  (docs/model.md), so one list of them serves `train` and `simulate --brain`.
"""

from __future__ import annotations

import argparse
import dataclasses
from functools import cache

from ..errors import UsageError
from ..model.config import Config


def _sections() -> list[str]:
    return [f.name for f in dataclasses.fields(Config)]


@cache
def _ordered(section: str) -> tuple[str, ...]:
    return tuple(f"{section}.{f.name}" for f in dataclasses.fields(getattr(Config(), section)))


def _section(name: str) -> frozenset[str]:
    return frozenset(_ordered(name))


def _keys(section: str, *names: str) -> frozenset[str]:
    return frozenset(f"{section}.{n}" for n in names)


def _table() -> dict[str, tuple[frozenset[str], frozenset[str] | None]]:
    """command -> (keys it reads without a brain, keys it reads with one; None:
    the command flies no brain, or only brains)."""
    genome = _section("genome") - {"genome.tail_twist"}  # tail_twist: a brain's tail output
    flight = genome | _section("servo") | _section("aero") | _section("sim")
    brain = flight | _section("genome") | _section("stage2")
    eq11 = _keys("fitness", "ka", "kb", "kc")
    steps = _keys("fitness", "steps")  # a flight's length without a brain and --seconds
    return {
        "evolve": (flight | _section("fitness") | _section("ga") | _section("stage1"), None),
        "train": (brain, None),  # stage 2 breeds with [stage2]'s own GA keys
        # simulate prints the eq. 11 fitness; view shows it for a stage-1 run's creatures
        "simulate": (flight | steps | eq11, brain | eq11),
        "view": (flight | steps | eq11, brain),
        "render": (flight | steps, brain),
        # plot's fitness figure takes ga.population from the run's own config.toml
        "plot": (flight | steps, brain),
        # the tunnel holds the fuselage: it reads no start (sim.speed, sim.roll_rate) but
        # flies under every other flight key; it scores nothing (no fitness keys)
        "tunnel": (flight - _keys("sim", "speed", "roll_rate"), None),
        # the gait search flies gait.steps (no fitness keys: it scores its own cost)
        "gait": (flight | _section("gait"), None),
        "export-mjcf": (genome | _keys("servo", "omega", "zeta", "armature", "elastic")
                        | _keys("sim", "substep", "gravity"), None),
        "genome random": (_keys("genome", "body_radius", "body_length", "segments",
                                "segment_length", "psi", "theta", "cycle", "control_points",
                                "tail_radius", "tail_bend", "tail_spread"), None),
    }


USES = _table()


def uses(command: str, brain: bool = False) -> frozenset[str]:
    """The keys `command` reads (with a brain on a path when `brain`)."""
    plain, with_brain = USES[command]
    return with_brain if brain and with_brain is not None else plain


def describe(keys: frozenset[str]) -> str:
    """Keys grouped by section in the config's order: 'sim.*' for a whole
    section, 'genome.* (not tail_twist)', 'fitness.{steps,ka}'."""
    parts = []
    for sec in _sections():
        every = _ordered(sec)
        names = [k.split(".", 1)[1] for k in every if k in keys]
        missing = [k.split(".", 1)[1] for k in every if k not in keys]
        if not names:
            continue
        if not missing:
            parts.append(f"{sec}.*")
        elif len(names) == 1:
            parts.append(f"{sec}.{names[0]}")
        else:  # whichever is shorter: the keys, or the section but the others
            parts.append(min(f"{sec}.{{{','.join(names)}}}",
                             f"{sec}.* (not {', '.join(missing)})", key=len))
    return ", ".join(parts)


def command_of(args: argparse.Namespace) -> str:
    """The command name of parsed arguments, as USES names it."""
    sub = getattr(args, "genome_command", None)
    return f"{args.command} {sub}" if sub else args.command


def refuse_unused(args: argparse.Namespace, brain: bool = False) -> None:
    """UsageError (one line) when a `--set` names a key the command does not
    read (`brain`: it flies a brain on a path); malformed items and unknown
    keys are left to Config.apply_overrides, whose messages say what is wrong."""
    command = command_of(args)
    used = uses(command, brain)
    known = frozenset().union(*(_section(sec) for sec in _sections()))
    unused = {}  # item -> key
    for item in getattr(args, "set", None) or []:
        key, eq, _ = item.partition("=")
        if eq and key.strip() in known and key.strip() not in used:
            unused[item] = key.strip()
    if not unused:
        return
    mode = hint = ""
    with_brain = USES[command][1]
    if with_brain is not None:
        mode = " with --brain" if brain else " without --brain"
        if not brain and set(unused.values()) <= with_brain:
            hint = " (a flight with --brain does)"
    raise UsageError(f"--set {', '.join(unused)}: {command}{mode} does not use "
                     f"{', '.join(dict.fromkeys(unused.values()))}{hint}; "
                     f"it uses {describe(used)}")
