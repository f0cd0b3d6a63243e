"""One flight, flown and recorded: what simulate (--record), render, plot and
view show, and what `patagia.fly` returns.

`fly_one` flies one creature in the C++ loop with recording on (with a
stage-2 brain on a path when given) and returns a `Flight`: the `Result`
and every recorded control step as arrays."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from ..errors import InputError
from ..model.config import Config
from .episode import Result, core_brain, core_path, episode_settings, fly

if TYPE_CHECKING:
    from ..model.brain import Brain
    from ..model.paths import FlightPath
    from .develop import Creature

BLOWN_UP = 1e7  # |qpos| above this is a blow-up's row, not a flight's


class FlightError(RuntimeError):
    """MuJoCo could not fly the creature (an internal failure: exit code 1)."""


@dataclass(frozen=True)
class Flight:
    """A recorded flight of one creature: T rows, row 0 the start and row k
    the state after control step k (`time[k] = k * sim.control_dt`). A is the
    number of actuators (wing joint DOFs), W = 2A + 4 the network's outputs,
    N the path's waypoints. Angles in rad, positions in m, world frame (z up,
    the start at sim.altitude) unless said otherwise."""

    result: Result              # the flight's metrics (Result.metrics(), path_metrics())
    time: np.ndarray            # (T,) s
    qpos: np.ndarray            # (T, nq) MuJoCo qpos: [:, :3] fuselage position, [:, 3:7] wxyz
    qvel: np.ndarray            # (T, nv) MuJoCo qvel: [:, :3] fuselage linear velocity (world)
    joint_target: np.ndarray    # (T, A) each wing joint's servo target, actuator order
    energy: np.ndarray          # (T,) J, MuJoCo's energy (meaningful when the model enables it)
    tail: np.ndarray            # (T, 3) tail bend, twist, spread in force at each row
    outputs: np.ndarray | None = None      # (T, W) network outputs (a brain's flight); row k
                                           # holds what it computed during step k - 1
    path: FlightPath | None = None         # the path a brain follows
    path_world: np.ndarray | None = None   # (N, 3) that path's waypoints, world
    path_target: np.ndarray | None = None  # (T, 3) the target point on the path, world

    @property
    def rows(self) -> int:
        return len(self.time)

    @property
    def position(self) -> np.ndarray:
        """(T, 3) the fuselage's position."""
        return self.qpos[:, :3]

    def row(self, t: float) -> int:
        """The recorded row at or just before time `t` (s), clipped to the flight."""
        return int(np.clip(np.searchsorted(self.time, t, side="right") - 1, 0, self.rows - 1))

    def sound(self) -> Flight:
        """The flight up to the row before a blow-up leaves non-finite or huge
        values in qpos (at least row 0): the part that can be drawn."""
        q = self.qpos
        ok = np.all(np.isfinite(q), axis=1) & np.all(np.abs(q) < BLOWN_UP, axis=1)
        n = max(1, self.rows if ok.all() else int(np.argmin(ok)))
        if n == self.rows:
            return self
        cut = {f.name: getattr(self, f.name)[:n] for f in dataclasses.fields(self)
               if f.name in _PER_ROW and getattr(self, f.name) is not None}
        return dataclasses.replace(self, **cut)


# the fields with one entry per recorded row
_PER_ROW = ("time", "qpos", "qvel", "joint_target", "energy", "tail", "outputs", "path_target")


def fly_one(creature: Creature, cfg: Config, steps: int | None = None,
            brain: Brain | None = None, path: FlightPath | None = None,
            aero: bool | None = None) -> Flight:
    """Fly `creature` for `steps` control steps (default: the stage's episode,
    stage2.steps with a brain, fitness.steps without) and record every step.
    With a stage-2 `brain` on `path`, heading failures are reported all along
    but never end the flight. `aero`: False switches aerodynamics off (None:
    as `cfg` says). FlightError when MuJoCo cannot fly it."""
    if (brain is None) != (path is None):
        raise InputError("a brain flies on a path: give both or neither")
    if steps is None:
        steps = cfg.fitness.steps if brain is None else cfg.stage2.steps
    settings = episode_settings(cfg, steps=steps, record=True, aero=aero)
    if brain is None:
        result = fly([creature], settings)[0]
    else:
        settings.check_time = steps * cfg.sim.control_dt
        settings.abort_on_heading_failure = False
        result = fly([creature], settings, 1, [core_brain(brain.layout, brain.weights)],
                     [core_path(path, cfg)])[0]
    if result.error or result.recording is None:
        raise FlightError(f"simulation failed: {result.error or 'nothing was recorded'}")
    return _recorded(result, cfg, path)


def fly_many(creatures: list[Creature], cfg: Config, steps: int | None = None,
             threads: int = 1) -> list[Flight | None]:
    """Fly each creature (no brain) for `steps` control steps (default:
    fitness.steps) on `threads` threads of the C++ loop, recording every step:
    the flights in order, None for one MuJoCo could not fly. The same flights
    as `fly_one`'s, whatever `threads`."""
    settings = episode_settings(cfg, steps=cfg.fitness.steps if steps is None else steps,
                                record=True)
    return [None if r.error or r.recording is None else _recorded(r, cfg, None)
            for r in fly(creatures, settings, threads)]


def _recorded(result: Result, cfg: Config, path: FlightPath | None) -> Flight:
    """The Flight of a result with its recording."""
    rec = result.recording
    return Flight(
        result=result, time=np.asarray(rec["time"]), qpos=np.asarray(rec["qpos"]),
        qvel=np.asarray(rec["qvel"]), joint_target=np.asarray(rec["target"]),
        energy=np.asarray(rec["energy"]), tail=np.asarray(rec["tail_pose"]),
        outputs=None if path is None else np.asarray(rec["outputs"]),
        path=path, path_world=None if path is None else path.world(cfg.sim.altitude),
        path_target=None if path is None else np.asarray(rec["path_target"]))
