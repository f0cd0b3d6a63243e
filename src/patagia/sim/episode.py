"""Episodes: fly developed creatures in the C++ loop and collect Results."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .. import _core
from ..model.brain import Layout
from ..model.config import Config
from ..model.paths import FlightPath
from .develop import Creature

END_REASONS = ("timeout", "ground", "blowup", "culled", "path_end")
GROUPS = ("survivor", "heading_failure", "blowup")


@dataclass
class Result:
    """Metrics of one flight (see `patagia simulate --json`)."""

    fitness: float
    time_aloft: float
    end_reason: str           # timeout, ground, blowup, culled or path_end
    distance_forward: float   # m along the start's forward axis (+x)
    mean_speed: float         # m/s
    mean_sink_rate: float     # mean vertical velocity, m/s; negative means descending
    mean_power_per_kg: float  # mean positive servo power per kg, W/kg
    final_position: list[float]
    steps: int
    error: str = ""
    recording: dict[str, np.ndarray] | None = field(default=None, repr=False)
    # stage 2 (a brain following a path)
    path_fitness: float = 0.0      # eq. 12-13, lower is better
    group: str = "survivor"        # survivor, heading_failure or blowup
    heading_failure: bool = False
    mean_path_distance: float = 0.0
    max_path_distance: float = 0.0
    completion: float = 0.0        # fraction of the path's arc length reached

    def metrics(self) -> dict[str, Any]:
        return {
            "fitness": self.fitness, "time_aloft": self.time_aloft,
            "end_reason": self.end_reason, "distance_forward": self.distance_forward,
            "mean_speed": self.mean_speed, "mean_sink_rate": self.mean_sink_rate,
            "mean_power_per_kg": self.mean_power_per_kg,
            "final_position": list(self.final_position), "steps": self.steps,
        }

    def to_dict(self) -> dict[str, Any]:
        """Every field as plain data (to cross a process boundary, e.g. Ray)."""
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Result:
        return cls(**data)

    def path_metrics(self) -> dict[str, Any]:
        return {"path_fitness": self.path_fitness, "group": self.group,
                "mean_path_distance": self.mean_path_distance,
                "max_path_distance": self.max_path_distance, "completion": self.completion,
                "heading_failure": self.heading_failure}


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
    s.altitude, s.speed, s.roll_rate = cfg.sim.altitude, cfg.sim.speed, cfg.sim.roll_rate
    s.blowup_speed = cfg.sim.blowup_speed
    if cull_threshold is not None and math.isfinite(cull_threshold):
        s.cull_step = max(1, int(round(s.steps * cfg.fitness.cull_fraction)))
        s.cull_threshold = cull_threshold
    s.record = record
    s.aero = aero_params(cfg, aero)
    st, g = cfg.stage2, cfg.genome
    s.k1, s.k2, s.k3 = st.k1, st.k2, st.k3
    s.penalty_heading, s.penalty_blowup = st.penalty_heading, st.penalty_blowup
    s.reach_distance = st.reach_distance
    s.cycle_min, s.cycle_max = g.cycle
    s.tail_bend_min, s.tail_bend_max = g.tail_bend
    s.tail_twist_max = max(abs(g.tail_twist[0]), abs(g.tail_twist[1]))
    s.tail_spread_min, s.tail_spread_max = g.tail_spread
    s.position_scale, s.velocity_scale = st.position_scale, st.velocity_scale
    s.gyro_scale = st.gyro_scale
    s.gyro_gravity = st.gyro == "gravity"
    s.abort_on_heading_failure = st.abort_heading_failures
    s.end_at_path_end = st.end_at_path_end
    return s


def fly(creatures: list[Creature], settings: _core.EpisodeSettings, threads: int = 1,
        brains: list[_core.Brain] | None = None,
        paths: list[_core.Path] | None = None) -> list[Result]:
    """Fly every creature (with brains[i] on paths[i] when given); results are in
    order and independent of `threads`."""
    raw = _core.run_batch([c.core for c in creatures], settings, threads, brains or [],
                          paths or [])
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
        path_fitness=float(r["path_fitness"]), group=GROUPS[r["group"]],
        heading_failure=bool(r["heading_failure"]),
        mean_path_distance=float(r["mean_path_distance"]),
        max_path_distance=float(r["max_path_distance"]), completion=float(r["completion"]),
    )


def core_path(path: FlightPath, cfg: Config) -> _core.Path:
    """The C++ path for a `FlightPath`, in world coordinates (the start at
    `sim.altitude`), with the target-point settings of `cfg`."""
    st = cfg.stage2
    return _core.Path(np.ascontiguousarray(path.world(cfg.sim.altitude)), st.lookahead,
                      st.target_time, st.target_min)


def core_brain(layout: Layout, weights: np.ndarray) -> _core.Brain:
    """The C++ network for a weight vector of `layout`."""
    w1, w2 = layout.split(weights)
    return _core.Brain(layout.n_in, layout.n_hidden, layout.n_out, np.ascontiguousarray(w1),
                       np.ascontiguousarray(w2))

