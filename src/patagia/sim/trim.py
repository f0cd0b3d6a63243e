"""Measure a creature's trim (model/trim.py): two flights with its own gait
and no brain. The first, from the config's start, finds the speed it settles
to; the second starts at that speed and is the trim: its steady part's mean
airspeed, glide ratio and sink, and whether it stays aloft, level and on its
heading after the config's start roll (spiral stability). A fraction of a
second of computing."""

from __future__ import annotations

import numpy as np

from ..model.config import Config
from ..model.genome import Genome
from ..model.trim import Trim
from .develop import develop
from .flight import Flight, fly_one
from .metrics import sound_rows, steady_glide

SETTLE_SECONDS = 60.0  # the first flight, from the config's start
TRIM_SECONDS = 100.0   # the trim flight; its steady part: sim/metrics.py steady_rows
STABLE_BANK = 30.0     # deg: the largest bank of a spirally stable glide's second half
STABLE_HEADING = 45.0  # deg: the largest heading change over that half


def attitude(quat: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(bank, heading) in degrees of (T, 4) w-x-y-z fuselage quaternions (x
    forward, z up): the roll about the forward axis and the yaw."""
    w, x, y, z = quat.T
    bank = np.degrees(np.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y)))
    heading = np.degrees(np.unwrap(np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))))
    return bank, heading


def _settled_speed(flight: Flight, start: float) -> float:
    """The mean airspeed over the last half of the rows flown."""
    n = sound_rows(flight)
    v = np.linalg.norm(flight.qvel[n // 2:n, :3], axis=1)
    return float(np.mean(v)) if v.size else start


def measure_trim(genome: Genome, cfg: Config) -> Trim:
    """The trim of `genome` flown under `cfg` (its servos, aerodynamics and
    start roll; the start speed only seeds the first flight)."""
    dt = cfg.sim.control_dt
    creature = develop(genome, cfg)
    first = fly_one(creature, cfg, steps=max(1, round(SETTLE_SECONDS / dt)))
    start = _settled_speed(first, cfg.sim.speed)
    at = Config.from_dict(cfg.to_dict())
    at.sim.speed = max(start, 1.0)
    flight = fly_one(develop(genome, at), at, steps=max(1, round(TRIM_SECONDS / dt)))
    result = flight.result
    glide = steady_glide(flight)
    n = max(sound_rows(flight), 2)  # a flight that ends at once: its two first rows
    bank, heading = attitude(flight.qpos[:n, 3:7])
    half = slice(n // 2, n)
    max_bank = float(np.max(np.abs(bank[half])))
    heading_change = float(np.ptp(heading[half]))
    aloft = result.end_reason == "timeout"
    return Trim(speed=glide.speed, glide_ratio=glide.glide_ratio, sink_rate=glide.sink_rate,
                spirally_stable=bool(aloft and max_bank <= STABLE_BANK
                                     and heading_change <= STABLE_HEADING),
                time_aloft=float(result.time_aloft), seconds=float(TRIM_SECONDS),
                start_speed=float(at.sim.speed), roll_rate=float(cfg.sim.roll_rate),
                max_bank=max_bank, heading_change=heading_change)
