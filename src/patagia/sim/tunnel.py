"""A wind tunnel (`patagia tunnel`, docs/model.md "Wind tunnel"): the fuselage
held at a speed and a pitch while the gait runs, and the aerodynamic force and
moment that holding it takes, over whole controller cycles.

It runs over MuJoCo's Python bindings with the Python loop's servo law and
aerodynamics (sim/pyloop.py: `plan`, `controller`, `apply_aero`, the same as
cpp/episode.cc and cpp/aero.cc), so the wings move and are loaded exactly as in
flight. Each physics substep puts the fuselage's free joint back at the held
pose and velocity before MuJoCo steps: the air meets it at `speed` along world
-x, its nose pitched up by `pitch`. The fuselage's mass is made very large and
its gravity cancelled (MuJoCo's gravcomp), so that within a substep the wings
swing about a base that neither falls nor recoils, as about a held one; the
wings keep their own mass, weight and servos. Nothing here changes how a
creature flies elsewhere: the tunnel flies a copy of the model."""

from __future__ import annotations

import copy
import math
from dataclasses import asdict, dataclass

import mujoco
import numpy as np

from ..model.config import Config
from .develop import Creature
from .episode import aero_params
from .flight import FlightError
from .pyloop import ServoStep, apply_aero, controller, plan, servo_power, servo_torques

# the held fuselage's mass and inertia in the tunnel's copy of the model, times
# its own: a base that recoils a thousandth as much (much more and MuJoCo's
# mass matrix becomes too ill-conditioned to solve)
HELD_MASS = 1e3
SETTLE = 2.0     # s: the servos' first move from the neutral start, not measured


@dataclass(frozen=True)
class Spread:
    """One quantity over the measured window's physics substeps."""

    mean: float
    std: float
    min: float
    max: float

    @classmethod
    def of(cls, x: np.ndarray) -> Spread:
        return cls(mean=float(np.mean(x)), std=float(np.std(x)), min=float(np.min(x)),
                   max=float(np.max(x)))


@dataclass(frozen=True)
class TunnelResult:
    """The cycle means and spreads of a tunnel run (forces in N, moment in N m,
    servo power in W per kg of the creature)."""

    speed: float            # m/s, the held airspeed
    pitch: float            # deg, nose up
    seconds: float          # s run
    window: float           # s measured: the last `cycles` whole cycles
    cycles: int             # whole controller cycles measured (0: the window after SETTLE)
    weight: float           # N, the creature's weight
    lift: Spread            # world up, perpendicular to the airflow
    thrust: Spread          # along the flight direction (world +x); negative: drag
    pitching_moment: Spread  # about the fuselage's lateral axis through the creature's
                             # centre of mass, nose up
    power_per_kg: Spread    # servo power, as the episode's mean_power_per_kg

    def to_dict(self) -> dict:
        out = asdict(self)
        return {"speed": out.pop("speed"), "pitch_deg": out.pop("pitch"), **{
            {"lift": "lift_N", "thrust": "thrust_N", "pitching_moment": "pitching_moment_Nm",
             "weight": "weight_N", "window": "window_s", "seconds": "seconds"}.get(k, k): v
            for k, v in out.items()}}


@dataclass(frozen=True)
class TunnelRun:
    """A tunnel run's result and its samples: per physics substep of the
    measured window, time (s), force (3, world, N) and moment (3, world, about
    the creature's centre of mass, N m); `qpos`, `qvel` the state the last
    sample was computed at."""

    result: TunnelResult
    time: np.ndarray
    force: np.ndarray
    moment: np.ndarray
    qpos: np.ndarray
    qvel: np.ndarray


def held_pose(pitch: float) -> np.ndarray:
    """The fuselage quaternion (w, x, y, z) pitched nose up by `pitch` degrees:
    a turn of -pitch about the lateral axis y (y left, z up)."""
    a = math.radians(pitch)
    return np.array([math.cos(a / 2), 0.0, -math.sin(a / 2), 0.0])


def run_tunnel(creature: Creature, cfg: Config, speed: float, pitch: float = 0.0,
               seconds: float = 6.0, held_mass: float = HELD_MASS) -> TunnelRun:
    """Hold `creature`'s fuselage at `speed` m/s and `pitch` degrees for
    `seconds` while its gait runs (from its neutral start, as a flight), and
    measure the last whole controller cycles after SETTLE s (half the run when
    shorter). `held_mass`: the fuselage's mass and inertia in the tunnel, times its own."""
    m = copy.deepcopy(creature.model)
    fus = creature.fuselage_body
    m.body_mass[fus] *= held_mass
    m.body_inertia[fus] *= held_mass
    m.body_gravcomp[fus] = 1.0
    pl = plan(creature)
    mass = creature.model.body_mass[1:]  # the creature's own masses, for its centre of mass
    aero = aero_params(cfg)
    d = mujoco.MjData(m)
    mujoco.mj_resetData(m, d)
    pos = np.array([0.0, 0.0, cfg.sim.altitude])
    quat = held_pose(pitch)
    vel = np.array([speed, 0.0, 0.0, 0.0, 0.0, 0.0])  # free joint: world linear, body angular

    def hold() -> None:
        d.qpos[:3], d.qpos[3:7], d.qvel[:6] = pos, quat, vel

    hold()
    mujoco.mj_forward(m, d)
    dt = m.opt.timestep
    n = max(1, round(seconds / dt))
    settle = min(SETTLE, n * dt / 2)
    cycles = int((n * dt - settle) // pl.cycle) if pl.cycle > 0 else 0
    window = cycles * pl.cycle if cycles else n * dt - settle
    first = n - max(1, round(window / dt))
    time = cycle_start = 0.0
    force, moment, power, times = [], [], [], []
    for i in range(n):
        while time >= cycle_start + pl.cycle:
            cycle_start += pl.cycle
        hold()
        mujoco.mj_step1(m, d)
        targets = pl.amplitude * controller(pl.points, pl.cycle, time - cycle_start, pl.fourier)
        sv = ServoStep.start(d, pl, targets, dt)
        apply_aero(m, d, aero, pl)
        if i >= first:
            w = d.xfrc_applied[1:]
            arm = d.xipos[1:] - (mass @ d.xipos[1:]) / creature.mass  # from the creature's COM
            force.append(w[:, :3].sum(axis=0))
            moment.append((w[:, 3:] + np.cross(arm, w[:, :3])).sum(axis=0))
            times.append(time)
            last = d.qpos.copy(), d.qvel.copy()
        mujoco.mj_step2(m, d)
        time = (i + 1) * dt
        if not np.all(np.isfinite(d.qacc)):
            raise FlightError(f"the tunnel's simulation diverged at {time:.3f} s")
        tau = servo_torques(m, d, pl, sv)
        if i >= first:
            power.append(servo_power(d, pl, tau))
    force, moment = np.array(force), np.array(moment)
    result = TunnelResult(
        speed=float(speed), pitch=float(pitch), seconds=n * dt, window=len(times) * dt,
        cycles=cycles, weight=creature.mass * cfg.sim.gravity,
        lift=Spread.of(force[:, 2]), thrust=Spread.of(force[:, 0]),
        # a pitch turns about world y, which stays the fuselage's lateral axis;
        # a turn about it by a positive angle lowers the nose
        pitching_moment=Spread.of(-moment[:, 1]),
        power_per_kg=Spread.of(np.array(power) / creature.mass))
    return TunnelRun(result=result, time=np.array(times), force=force, moment=moment,
                     qpos=last[0], qvel=last[1])
