"""Episodes: fly developed creatures in the C++ loop and collect Results."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from . import _core
from .config import Config
from .develop import Creature

END_REASONS = ("timeout", "ground", "blowup", "culled")


@dataclass
class Result:
    """Metrics of one flight (see `patagia simulate --json`)."""

    fitness: float
    time_aloft: float
    end_reason: str           # timeout, ground, blowup or culled
    distance_forward: float   # m along the start's forward axis (+x)
    mean_speed: float         # m/s
    mean_sink_rate: float     # mean vertical velocity, m/s; negative means descending
    mean_power_per_kg: float  # mean positive servo power per kg, W/kg
    final_position: list[float]
    steps: int
    error: str = ""
    recording: dict[str, np.ndarray] | None = field(default=None, repr=False)

    def metrics(self) -> dict[str, Any]:
        return {
            "fitness": self.fitness, "time_aloft": self.time_aloft,
            "end_reason": self.end_reason, "distance_forward": self.distance_forward,
            "mean_speed": self.mean_speed, "mean_sink_rate": self.mean_sink_rate,
            "mean_power_per_kg": self.mean_power_per_kg,
            "final_position": list(self.final_position), "steps": self.steps,
        }


def aero_params(cfg: Config, enabled: bool | None = None) -> _core.AeroParams:
    a = cfg.aero
    p = _core.AeroParams()
    p.enabled = a.enabled if enabled is None else enabled
    for name in ("rho", "cl0", "cl_slope", "alpha_stall", "stall_sharpness", "cd0", "induced",
                 "cd_max", "body_cd"):
        setattr(p, name, getattr(a, name))
    return p


def episode_settings(cfg: Config, steps: int | None = None, record: bool = False,
                     aero: bool | None = None,
                     cull_threshold: float | None = None) -> _core.EpisodeSettings:
    s = _core.EpisodeSettings()
    s.control_dt = cfg.sim.control_dt
    s.substeps = cfg.sim.substeps
    s.steps = cfg.fitness.steps if steps is None else steps
    s.ka, s.kb, s.kc = cfg.fitness.ka, cfg.fitness.kb, cfg.fitness.kc
    s.altitude, s.speed = cfg.sim.altitude, cfg.sim.speed
    s.blowup_speed = cfg.sim.blowup_speed
    if cull_threshold is not None and math.isfinite(cull_threshold):
        s.cull_step = max(1, int(round(s.steps * cfg.fitness.cull_fraction)))
        s.cull_threshold = cull_threshold
    s.record = record
    s.aero = aero_params(cfg, aero)
    return s


def fly(creatures: list[Creature], settings: _core.EpisodeSettings,
        threads: int = 1) -> list[Result]:
    """Fly every creature; results are in order and independent of `threads`."""
    raw = _core.run_batch([c.core for c in creatures], settings, threads)
    return [_result(r) for r in raw]


def _result(r: dict) -> Result:
    return Result(
        fitness=float(r["fitness"]), time_aloft=float(r["time_aloft"]),
        end_reason=END_REASONS[r["end_reason"]],
        distance_forward=float(r["distance_forward"]), mean_speed=float(r["mean_speed"]),
        mean_sink_rate=float(r["mean_sink_rate"]),
        mean_power_per_kg=float(r["mean_power_per_kg"]),
        final_position=[float(x) for x in r["final_position"]], steps=int(r["steps"]),
        error=str(r["error"]), recording=r.get("recording"),
    )
