"""A creature's trim: how it glides when left alone, measured on the creature
(sim/trim.py) and recorded in its stage-1 run folder (trim.json), and the
stage-2 settings that follow from it (docs/model.md, "Trim").

Stage 2 starts a flight at the creature's own speed, tilts the built-in paths
so that they are a little steeper than its glide (a path flatter than its glide
is one it cannot follow without climbing), sets the target's lead distance and
makes a flight long enough to finish the path. Plain data: no MuJoCo."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields
from typing import Any

from ..errors import InputError

# a path this much steeper than the creature's glide: its glide ratio x this
GLIDE_MARGIN = 0.8
PATH_GLIDE_MIN = 1.0  # the steepest path slope a trim gives, 1 m down per metre
# the target's lead distance, m: the slow creature's course brain flew with the
# target 3.25 s ahead at 26.5 m/s (benchmarks/RESULTS.md)
LEAD_DISTANCE = 86.0
LEAD_TIME = (2.0, 6.0)  # s, the lead time's range
# a flight lasts this many times the path's length at the trim speed
LENGTH_MARGIN = 1.3


class TrimError(InputError):
    """A trim record that is not one (one clear line)."""


@dataclass(frozen=True)
class Trim:
    """How a creature glides from its own speed (sim/trim.py `measure_trim`):
    the means over the steady part of a flight of `seconds` started at
    `start_speed`, after a start roll of `roll_rate`."""

    speed: float            # m/s, mean airspeed
    glide_ratio: float      # horizontal distance flown per metre of height lost
    sink_rate: float        # m/s, mean descent (positive: down)
    spirally_stable: bool   # aloft the whole flight, level and on its heading at the end
    time_aloft: float       # s
    seconds: float          # s, the flight's length
    start_speed: float      # m/s
    roll_rate: float        # rad/s, the start roll
    max_bank: float         # deg, the largest bank over the flight's second half
    heading_change: float   # deg, over the flight's second half

    @property
    def aloft(self) -> bool:
        return self.time_aloft >= self.seconds - 1e-9

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: Any, where: str = "trim") -> Trim:
        if not isinstance(data, dict):
            raise TrimError(f"{where}: expected an object")
        values = {}
        for f in fields(cls):
            v = data.get(f.name)
            if f.type == "bool":
                if not isinstance(v, bool):
                    raise TrimError(f"{where}: {f.name} must be true or false")
            elif isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
                raise TrimError(f"{where}: {f.name} must be a finite number")
            values[f.name] = v
        if values["speed"] <= 0 or values["seconds"] <= 0:
            raise TrimError(f"{where}: speed and seconds must be positive")
        return cls(**values)

    def summary(self) -> str:
        stable = "spirally stable" if self.spirally_stable else "not spirally stable"
        return (f"trim {self.speed:.1f} m/s, glide ratio {self.glide_ratio:.2f}, sink "
                f"{self.sink_rate:.2f} m/s, {self.time_aloft:.0f} of {self.seconds:.0f} s "
                f"aloft, {stable}")


def stage2_settings(trim: Trim, path_length: float, control_dt: float) -> dict[str, Any]:
    """The stage-2 config keys that follow from `trim` for paths of up to
    `path_length` m: the start speed, the built-in paths' glide slope, the
    target's lead time, the flight's length, and a level start (no roll)."""
    speed = round(trim.speed, 1)
    glide = max(PATH_GLIDE_MIN, GLIDE_MARGIN * trim.glide_ratio) if trim.glide_ratio > 0 \
        else PATH_GLIDE_MIN
    lead = min(max(LEAD_DISTANCE / speed, LEAD_TIME[0]), LEAD_TIME[1])
    steps = math.ceil(LENGTH_MARGIN * path_length / speed / control_dt)
    return {"sim.speed": speed, "sim.roll_rate": 0.0,
            "stage2.path_glide_ratio": round(glide, 1),
            "stage2.target_time": round(lead, 2), "stage2.steps": steps}
