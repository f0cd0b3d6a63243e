"""Flight metrics of a recorded `Flight` (sim/flight.py): the steady part of a
flight and its glide (speed, sink, glide ratio), and the gait as flown
(wingbeat frequency, stroke amplitude, Strouhal number). What `patagia
simulate` reports beside the episode's own metrics and what the trim
(sim/trim.py) measures; docs/model.md, "Flight metrics", defines each.

Every metric is a finite number or None (JSON null) when it cannot be
computed: a flight without a stroke (its gait holds every root joint still)
has no wingbeat frequency and no Strouhal number."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import mujoco
import numpy as np

if TYPE_CHECKING:
    from .develop import Creature
    from .flight import Flight

STEADY_FROM = 20.0      # s: a flight's steady part starts here (the second half when shorter)
MAX_GLIDE_RATIO = 1e3   # reported for a flight that holds or gains height
STROKE_MIN = math.radians(0.1)  # rad: a root joint target's peak-to-peak below this: no stroke
ROOT_JOINTS = ("L0_theta", "L0_psi", "R0_theta", "R0_psi")  # the wing-root joints


FLAP_JOINTS = ("L0_theta", "R0_theta")  # the wing-root θ joints: flapping about the body axis


def root_columns(nq: int, joints: tuple[str, ...] = ROOT_JOINTS) -> list[int]:
    """The qpos columns of `joints` (of ROOT_JOINTS) in a creature's model of
    `nq` positions: the free joint's 7, then one hinge per wing joint, the left
    wing's chain (θ, ψ per segment) before the right's (develop.py)."""
    half = (nq - 7) // 2
    column = dict(zip(ROOT_JOINTS, (7, 8, 7 + half, 8 + half), strict=True))
    return [column[j] for j in joints]


def root_stroke(qpos: np.ndarray, joints: tuple[str, ...] = ROOT_JOINTS) -> float:
    """Degrees: the largest peak-to-peak angle of the wing-root `joints` over
    the rows of `qpos` (the stroke as flown)."""
    if len(qpos) == 0:
        return 0.0
    angles = qpos[:, root_columns(qpos.shape[1], joints)]
    return float(np.degrees(np.ptp(angles, axis=0).max()))


# ------------------------------------------------------------ steady part
def sound_rows(flight: Flight) -> int:
    """Rows recorded before the flight ended in a blow-up (all of them when it did not)."""
    return flight.sound().rows


def steady_rows(flight: Flight) -> slice:
    """The rows of the flight's steady part: from STEADY_FROM s, or from half
    way for a flight of its sound part shorter than twice that, to the end of
    its sound part; at least its two last sound rows (its two first when it
    ends at once)."""
    n = max(sound_rows(flight), 2)
    t = flight.time[:n]
    return slice(min(int(np.searchsorted(t, min(STEADY_FROM, t[-1] / 2))), n - 2), n)


@dataclass(frozen=True)
class Glide:
    """Means over a flight's steady part (air at rest: airspeed = ground speed)."""

    speed: float             # m/s, mean airspeed (the fuselage's)
    horizontal_speed: float  # m/s
    sink_rate: float         # m/s, mean descent (positive: down)

    @property
    def glide_ratio(self) -> float:
        """Horizontal distance per metre of height lost; MAX_GLIDE_RATIO for a
        flight that holds or gains height, and at most that."""
        if not self.sink_rate > 0:
            return MAX_GLIDE_RATIO
        return min(self.horizontal_speed / self.sink_rate, MAX_GLIDE_RATIO)


def steady_glide(flight: Flight) -> Glide:
    """The glide over the flight's steady part (`steady_rows`)."""
    vel = flight.qvel[steady_rows(flight), :3]
    return Glide(speed=float(np.mean(np.linalg.norm(vel, axis=1))),
                 horizontal_speed=float(np.mean(np.linalg.norm(vel[:, :2], axis=1))),
                 sink_rate=float(-np.mean(vel[:, 2])))


# ------------------------------------------------------------- the stroke
def string_length(x: np.ndarray, t: np.ndarray, periods: np.ndarray) -> np.ndarray:
    """For each trial period, the Lafler-Kinman string length of the samples
    x(t) folded at it: the squared steps between phase neighbours (cyclic) over
    the variance. Smallest at the signal's period; a multiple of it folds the
    same curve at half the density (about four times longer), a fraction of it
    folds different parts of the curve on each other."""
    x = x - x.mean()
    norm = float(x @ x)
    out = np.empty(len(periods))
    for i in range(0, len(periods), 64):  # in chunks: (64, samples) arrays
        p = periods[i:i + 64, None]
        order = np.argsort(np.mod(t[None, :], p), axis=1, kind="stable")
        folded = x[order]
        steps = np.diff(folded, axis=1, append=folded[:, :1])
        out[i:i + 64] = np.einsum("ij,ij->i", steps, steps) / norm
    return out


def gait_period(x: np.ndarray, dt: float, shortest: float, longest: float) -> float | None:
    """The period (s) of samples `x` taken every `dt` s, searched from
    `shortest` to `longest` s (and MARGIN beyond, so that a period at an end of
    the range is refined on both sides): the fold with the shortest string
    (`string_length`). On the first HEAD samples a grid in frequency on which
    a fold drifts by a fifth of a cycle over them finds the candidates (its
    local minima: the period, its multiples, near-aliases of the coarse
    sampling); each is refined (`_refine`) and the shortest refined string
    wins. Windows four times longer refine it in turn, up to all the samples.
    None for fewer than 4 samples or a constant signal."""
    x = np.asarray(x, dtype=float)
    if len(x) < 4 or not np.ptp(x) > 0 or not 0 < shortest <= longest:
        return None
    t = np.arange(len(x)) * dt
    lo, hi = 1.0 / (longest * (1 + MARGIN)), 1.0 / (shortest * (1 - MARGIN))
    n = min(len(x), HEAD)
    df = 0.2 / (n * dt)
    freqs = np.linspace(lo, hi, max(3, int(math.ceil((hi - lo) / df)) + 1))
    theta = string_length(x[:n], t[:n], 1.0 / freqs)
    inner = (theta[1:-1] <= theta[:-2]) & (theta[1:-1] <= theta[2:])
    minima = np.flatnonzero(np.concatenate([[theta[0] <= theta[1]], inner,
                                            [theta[-1] <= theta[-2]]]))
    best = min(_refine(x[:n], t[:n], freqs[i], df, lo, hi) for i in minima)[1]
    while n < len(x):
        df, n = 0.2 / (n * dt), min(len(x), 4 * n)
        best = _refine(x[:n], t[:n], best, 2 * df, lo, hi)[1]
    return float(1.0 / best)


def _refine(x: np.ndarray, t: np.ndarray, centre: float, width: float, lo: float,
            hi: float) -> tuple[float, float]:
    """(string length, frequency) of the best fold of `x` within `width` Hz of
    `centre`, on REFINE grids of REFINE_POINTS, each 8 times narrower about the
    last's best, at the middle of its plateau (an exactly periodic signal
    sampled a whole number of times per cycle folds equally well over a small
    range)."""
    for _ in range(REFINE):
        fine = np.linspace(max(lo, centre - width), min(hi, centre + width), REFINE_POINTS)
        theta = string_length(x, t, 1.0 / fine)
        low = float(theta.min())
        centre, width = float(np.mean(fine[theta <= low * (1 + 1e-9) + 1e-15])), width / 8
    return low, centre


HEAD = 256          # gait_period: samples of the first, global search
REFINE = 4          # levels of refinement
REFINE_POINTS = 41  # trial frequencies a level
MARGIN = 0.05       # the search reaches this fraction beyond its range


def wingtips(creature: Creature) -> list[tuple[int, np.ndarray]]:
    """Each wing's tip (left, then right): the segment end farthest from the
    body's axis at rest, as (MuJoCo body, point in that body's frame)."""
    m = creature.model
    out = []
    for side in "LR":
        segs = [s for s in creature.segments if s.name.startswith(side)]
        tip = max(segs, key=lambda s: abs(float(s.start[1] + s.rot[1, 2] * s.length)))
        out.append((mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, tip.name),
                    np.array([0.0, 0.0, tip.length])))
    return out


def wingtip_heights(creature: Creature, qpos: np.ndarray) -> np.ndarray:
    """(T, 2) the left and right wingtips' height above the fuselage's centre
    in the fuselage's frame (its z axis, up at rest), m, for (T, nq) qpos rows.
    Summed in a fixed order over Python floats, not with numpy's `@` (the
    BLAS picks its kernel by CPU; stage 1's fitness uses it: develop.py)."""
    m = creature.model
    d = mujoco.MjData(m)
    fus = creature.fuselage_body
    tips = wingtips(creature)
    out = np.empty((len(qpos), len(tips)))
    for k, q in enumerate(qpos):
        d.qpos[:] = q
        mujoco.mj_kinematics(m, d)
        up = d.xmat[fus].tolist()[2::3]  # the fuselage's z axis: its matrix's third column
        centre = d.xipos[fus].tolist()
        for j, (body, point) in enumerate(tips):
            rot, pos, p = d.xmat[body].tolist(), d.xpos[body].tolist(), point.tolist()
            h = 0.0
            for i in range(3):
                tip = pos[i] + (rot[3 * i] * p[0] + rot[3 * i + 1] * p[1] + rot[3 * i + 2] * p[2])
                h += up[i] * (tip - centre[i])
            out[k, j] = h
    return out


def flight_metrics(creature: Creature, flight: Flight) -> dict[str, Any]:
    """The steady part's glide and the gait's stroke as flown, as reported by
    `patagia simulate` (docs/model.md, "Flight metrics"): finite numbers, or
    None where there is no stroke (wingbeat_hz, strouhal)."""
    rows = steady_rows(flight)
    glide = steady_glide(flight)
    names = list(creature.joint_names)
    roots = [names.index(j) for j in ROOT_JOINTS]
    qpos = flight.qpos[rows]
    angles = qpos[:, root_columns(creature.model.nq)]
    targets = flight.joint_target[rows][:, roots]
    largest = int(np.argmax(np.ptp(angles, axis=0)))
    amplitude = root_stroke(qpos)
    wingbeat = strouhal = None
    if np.ptp(targets[:, largest]) >= STROKE_MIN:
        period = gait_period(targets[:, largest], creature.config.sim.control_dt,
                             *creature.config.genome.cycle)
        if period is not None:
            wingbeat = 1.0 / period
            excursion = float(np.mean(np.ptp(wingtip_heights(creature, qpos), axis=0)))
            strouhal = strouhal_number(wingbeat, excursion, glide.speed)
    return {"wingbeat_hz": _finite(wingbeat), "stroke_amplitude_deg": _finite(amplitude),
            "strouhal": _finite(strouhal), "steady_speed": _finite(glide.speed),
            "steady_glide_ratio": _finite(glide.glide_ratio),
            "steady_sink_rate": _finite(glide.sink_rate)}


def flown_strouhal(creature: Creature, qpos: np.ndarray, qvel: np.ndarray) -> float:
    """A stage-1 flight's Strouhal number over its rows `qpos`, `qvel`: the
    genome's wingbeat (1 / cycle: in stage 1 the gait runs at it exactly),
    the wingtips' mean peak-to-peak height above the fuselage (as `strouhal`
    in `flight_metrics`) and the mean airspeed of the rows; 0 for fewer than
    two rows or no speed."""
    if len(qpos) < 2:
        return 0.0
    excursion = math.fsum(np.ptp(wingtip_heights(creature, qpos), axis=0).tolist()) / 2
    speed = math.fsum(math.sqrt(x * x + y * y + z * z) for x, y, z in qvel[:, :3].tolist()) \
        / len(qvel)
    st = strouhal_number(1.0 / creature.genome.cycle, excursion, speed)
    return st if st is not None and math.isfinite(st) else 0.0


def strouhal_number(frequency: float, excursion: float, speed: float) -> float | None:
    """f·A/U: wingbeat frequency (Hz) times the wingtip's vertical
    peak-to-peak excursion (m) over the airspeed (m/s); None at no speed."""
    return frequency * excursion / speed if speed > 0 else None


def _finite(v: float | None) -> float | None:
    return v if v is not None and math.isfinite(v) else None
