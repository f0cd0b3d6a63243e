"""patagia: evolve physically simulated flying creatures (Shim & Kim) in MuJoCo.

The public API, for use from Python (docs/api.md shows it at work):

    from patagia import Config, Genome, FlightPath, develop, fly, evolve, train

- `Config`: every setting, Table 1 defaults (`patagia.model.config`).
- `Genome`, `random_genome`: a creature's body and gait (`patagia.model.genome`).
- `Brain`, `Layout`: a stage-2 network and its layout (`patagia.model.brain`).
- `FlightPath`, `builtin_path`, `random_path`, `load_path`: paths to follow
  (`patagia.model.paths`).
- `develop(genome, cfg)`: the MuJoCo model of a genome (`patagia.sim.develop`).
- `fly(creature, cfg, steps, ...)`: one flight, recorded: a `Flight` (its `Result`
  and every control step's state, `patagia.sim.flight`).
- `evolve(cfg, out, ...)`: stage 1 into a run folder (`patagia.stages.stage1`).
- `train(cfg, genome, paths, out, ...)`: stage 2 into a run folder (`patagia.stages.stage2`).

Names load on first use, so `import patagia.model` stays free of MuJoCo."""

from __future__ import annotations

import importlib
from typing import Any

__version__ = "0.1.0"

# public name -> (module, attribute)
_API = {
    "Config": ("patagia.model.config", "Config"),
    "Genome": ("patagia.model.genome", "Genome"),
    "random_genome": ("patagia.model.genome", "random_genome"),
    "Brain": ("patagia.model.brain", "Brain"),
    "Layout": ("patagia.model.brain", "Layout"),
    "FlightPath": ("patagia.model.paths", "FlightPath"),
    "builtin_path": ("patagia.model.paths", "builtin"),
    "random_path": ("patagia.model.paths", "random_path"),
    "load_path": ("patagia.model.paths", "load_path"),
    "InputError": ("patagia.errors", "InputError"),
    "develop": ("patagia.sim.develop", "develop"),
    "Result": ("patagia.sim.episode", "Result"),
    "Flight": ("patagia.sim.flight", "Flight"),
    "fly": ("patagia.sim.flight", "fly_one"),
    "evolve": ("patagia.stages.stage1", "evolve"),
    "train": ("patagia.stages.stage2", "train"),
}
__all__ = sorted(_API)


def __getattr__(name: str) -> Any:
    try:
        module, attr = _API[name]
    except KeyError:
        raise AttributeError(f"module 'patagia' has no attribute {name!r}") from None
    value = getattr(importlib.import_module(module), attr)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(list(globals()) + __all__)
