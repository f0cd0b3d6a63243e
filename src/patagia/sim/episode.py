"""Episodes: fly developed creatures in the C++ loop and collect Results."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from .. import _core
from ..model.brain import Layout
from ..model.config import Config
from ..model.paths import FlightPath
from .develop import Creature

# the names, in the C++ enums' order, as cpp/bindings.cc binds them
END_REASONS = tuple(e.name for e in _core.EndReason)
GROUPS = tuple(g.name for g in _core.Group)
# every field of a Result, as cpp/bindings.cc binds them (stated in cpp/episode.h)
FIELDS = tuple(k for k, v in vars(_core.Result).items() if isinstance(v, property))


class Result(_core.Result):
    """Metrics of one flight (see `patagia simulate --json`): the C++ core's
    Result, whose fields cpp/episode.h states and cpp/bindings.cc binds
    (`FIELDS`): fitness, time_aloft, end_reason (one of `END_REASONS`),
    distance_forward (m along +x), mean_speed, mean_sink_rate (m/s, negative
    descending), mean_power_per_kg (W/kg), final_position, steps, error, the
    recording (a dict of arrays, or None), and for stage 2 path_fitness (eq.
    12-13), group (one of `GROUPS`), heading_failure, mean_path_distance,
    max_path_distance and completion.

    `Result(**fields)` builds one in Python (unnamed fields are zero, "timeout",
    "survivor"); `to_dict` and `from_dict` carry one as plain data (Ray), and
    so does pickle."""

    def __init__(self, **fields: Any) -> None:
        super().__init__()
        for name, value in fields.items():
            if name not in FIELDS:
                raise TypeError(f"Result has no field {name!r}")
            setattr(self, name, value)

    @classmethod
    def _of_flight(cls, flown: _core.Result) -> Result:
        """The Result of a flight, its recording moved over (no copy)."""
        recording = flown.take_recording()
        r = cls.__new__(cls)
        _core.Result.__init__(r, flown)  # copies the fields (the recording is gone)
        r.recording = recording
        return r

    @property
    def recording(self) -> dict[str, np.ndarray] | None:
        """Per control step (row 0 the start): time, qpos, qvel, target,
        energy, tail_pose, and on a path path_target and outputs; None when the
        flight was not recorded."""
        try:
            return self.__dict__["recording"]
        except KeyError:
            rec = self.__dict__["recording"] = super().recording
            return rec

    @recording.setter
    def recording(self, value: dict[str, np.ndarray] | None) -> None:
        self.__dict__["recording"] = value

    def metrics(self) -> dict[str, Any]:
        """The flight's metrics as reported (`simulate --json`): a number that
        is not finite (an overflow of absurd settings; the core's checks keep
        every ordinary flight's finite, a blow-up's included) is None, so the
        report is valid JSON (null), never NaN or Infinity."""
        return {
            "fitness": _reported(self.fitness), "time_aloft": _reported(self.time_aloft),
            "end_reason": self.end_reason, "distance_forward": _reported(self.distance_forward),
            "mean_speed": _reported(self.mean_speed),
            "mean_sink_rate": _reported(self.mean_sink_rate),
            "mean_power_per_kg": _reported(self.mean_power_per_kg),
            "final_position": [_reported(x) for x in self.final_position], "steps": self.steps,
        }

    def path_metrics(self) -> dict[str, Any]:
        """The stage-2 metrics as reported, by the rule of `metrics`."""
        return {"path_fitness": _reported(self.path_fitness), "group": self.group,
                "mean_path_distance": _reported(self.mean_path_distance),
                "max_path_distance": _reported(self.max_path_distance),
                "completion": _reported(self.completion),
                "heading_failure": self.heading_failure}

    def to_dict(self) -> dict[str, Any]:
        """Every field as plain data (numbers, strings, a list, a dict of arrays)."""
        return {name: getattr(self, name) for name in FIELDS}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Result:
        return cls(**data)

    def __reduce__(self):
        return (_from_dict, (self.to_dict(),))

    def __repr__(self) -> str:
        shown = ", ".join(f"{k}={getattr(self, k)!r}" for k in FIELDS if k != "recording")
        return f"Result({shown})"


def _reported(value: float) -> float | None:
    """A metric as reported: itself when finite, None (JSON null) otherwise."""
    return value if math.isfinite(value) else None


def _from_dict(data: dict[str, Any]) -> Result:
    return Result.from_dict(data)


def aero_params(cfg: Config, enabled: bool | None = None) -> _core.AeroParams:
    """The C++ aero parameters, every field from `cfg` (the C++ struct has no
    defaults of its own: Table 1 lives in config.py)."""
    a = cfg.aero
    p = _core.AeroParams()
    p.enabled = a.enabled if enabled is None else enabled
    for name in ("rho", "cl0", "cl_slope", "alpha_stall", "stall_sharpness", "cd0", "induced",
                 "cd_max", "body_cd"):
        setattr(p, name, getattr(a, name))
    _check_set(p, "AeroParams")
    return p


def episode_settings(cfg: Config, steps: int | None = None, record: bool = False,
                     aero: bool | None = None,
                     cull_threshold: float | None = None) -> _core.EpisodeSettings:
    """The C++ episode settings, every field from `cfg` (the C++ struct has no
    defaults of its own: Table 1 lives in config.py). No cull unless a finite
    `cull_threshold` is given; heading checks never (check_time 0) until the
    caller sets check_time."""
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
    else:
        s.cull_step, s.cull_threshold = -1, -math.inf
    s.record = record
    s.aero = aero_params(cfg, aero)
    st, g = cfg.stage2, cfg.genome
    s.k1, s.k2, s.k3 = st.k1, st.k2, st.k3
    s.penalty_heading, s.penalty_blowup = st.penalty_heading, st.penalty_blowup
    s.check_time = 0.0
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
    _check_set(s, "EpisodeSettings")
    return s


def unset_fields(obj: object) -> list[str]:
    """The float fields of a bound C++ settings struct still NaN (never set)."""
    out = []
    for name, attr in vars(type(obj)).items():
        if isinstance(attr, property):
            value = getattr(obj, name)
            if isinstance(value, float) and math.isnan(value):
                out.append(name)
    return out


def _check_set(obj: object, what: str) -> None:
    missing = unset_fields(obj)
    if missing:
        raise RuntimeError(f"{what}: fields left unset: {', '.join(missing)}")


def fly(creatures: list[Creature], settings: _core.EpisodeSettings, threads: int = 1,
        brains: list[_core.Brain] | None = None,
        paths: list[_core.Path] | None = None) -> list[Result]:
    """Fly every creature (with brains[i] on paths[i] when given); results are in
    order and independent of `threads`."""
    flown = _core.run_batch([c.core for c in creatures], settings, threads, brains or [],
                            paths or [])
    return [Result._of_flight(r) for r in flown]


def core_path(path: FlightPath, cfg: Config) -> _core.Path:
    """The C++ path for a `FlightPath`, in world coordinates (the start at
    `sim.altitude`), with the target-point settings of `cfg`."""
    st = cfg.stage2
    return _core.Path(np.ascontiguousarray(path.world(cfg.sim.altitude)), st.lookahead,
                      st.target_time, st.target_min)


def core_brain(layout: Layout, weights: np.ndarray) -> _core.Brain:
    """The C++ network for a weight vector of `layout`, with the layout's
    offsets (the loop computes none of them: model/brain.py defines them)."""
    w1, w2 = layout.split(weights)
    offsets = _core.NetLayout()
    for name, value in layout.offsets.items():
        setattr(offsets, name, value)
    return _core.Brain(layout.n_in, layout.n_hidden, layout.n_out, np.ascontiguousarray(w1),
                       np.ascontiguousarray(w2), offsets)

