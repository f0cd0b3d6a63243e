"""`patagia plot`: figures of a creature or a run folder with matplotlib (Agg):
the lift and drag coefficients (the paper's Fig. 8), the controller signals
(Fig. 6), the flight (top, side and 3D), and a run's fitness over generations; for a
stage-2 brain on a path also the network outputs beside the joint targets
they make (Fig. 15), the flight against the path, and the path fitness,
check time and groups over generations; and several runs of one stage compared
(best fitness, and the aloft fraction or the best's completion)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ..errors import InputError
from ..files import atomic_open
from ..runs import load_brain, load_creature_genome, read_history, run_stage, trained_path

if TYPE_CHECKING:
    from matplotlib.figure import Figure

    from ..model.brain import Brain
    from ..model.config import Config
    from ..model.genome import Genome
    from ..model.paths import FlightPath
    from ..sim.develop import Creature
    from ..sim.flight import Flight

FIGURES = ("coefficients", "controller", "flight")  # for every creature
RUN_FIGURES = ("fitness",)                            # for a stage-1 run folder
BRAIN_FIGURES = ("outputs",)   # a brain on a path: and its flight against the path
STAGE2_RUN_FIGURES = ("path_fitness",)                    # for a stage-2 run folder


def _pyplot() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


# ------------------------------------------------------------ coefficients
def coefficient_curves(cfg: Config, n: int = 721) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """alpha (rad) over (-pi, pi] and _core.coefficients' (cl, cd) there."""
    from .. import _core
    from ..sim.episode import aero_params

    aero = aero_params(cfg, True)
    alpha = np.linspace(-math.pi, math.pi, n)[1:]
    cl, cd = np.array([_core.coefficients(aero, float(a)) for a in alpha]).T
    return alpha, cl, cd


def coefficients_figure(cfg: Config) -> Figure:
    plt = _pyplot()
    alpha, cl, cd = coefficient_curves(cfg)
    deg = np.degrees(alpha)
    fig, ax = plt.subplots(figsize=(7, 4.2))
    ax.plot(deg, cl, label="lift $C_L$", color="tab:blue", lw=2)
    ax.plot(deg, cd, label="drag $C_D$", color="tab:red", lw=2)
    stall = math.degrees(cfg.aero.alpha_stall)
    for s in (-stall, stall):
        ax.axvline(s, color="0.6", ls=":", lw=1)
    ax.axhline(0, color="0.3", lw=0.6)
    ax.set_xlim(-180, 180)
    ax.set_xticks(range(-180, 181, 45))
    ax.set_xlabel("angle of attack α (°)")
    ax.set_ylabel("coefficient")
    ax.set_title(f"Lift and drag coefficients (stall at ±{stall:.0f}°)")
    ax.legend(loc="upper left")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    return fig


# --------------------------------------------------------------- controller
def controller_signals(creature: Creature, cycles: float = 2.0,
                       n: int = 400) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Time (s) over `cycles` cycles and each joint's target (rad), from
    _core.controller (eq. 1) times the joint's amplitude."""
    from .. import _core

    g = creature.genome
    u = _core.fourier_controller if creature.config.sim.controller == "fourier" \
        else _core.controller
    t = np.linspace(0.0, cycles * g.cycle, n)
    out: dict[str, np.ndarray] = {}
    for a, name in enumerate(creature.joint_names):
        seg, dof = name.rsplit("_", 1)
        s = g.segments[int(seg[1:])]
        pts = np.ascontiguousarray(s.theta_controller if dof == "theta" else s.psi_controller,
                                   dtype=np.float64)
        out[name] = creature.amplitudes[a] * np.array([u(pts, g.cycle, float(x)) for x in t])
    return t, out


def controller_figure(creature: Creature) -> Figure:
    """The left wing's joint targets (the right wing mirrors them)."""
    plt = _pyplot()
    t, sig = controller_signals(creature)
    g = creature.genome
    fig, axes = plt.subplots(2, 1, figsize=(8.5, 5.2), sharex=True)
    cmap = plt.get_cmap("viridis")
    k = len(g.segments)
    for dof, ax, label in (("theta", axes[0], "θ (flap/dihedral)"),
                           ("psi", axes[1], "ψ (sweep)")):
        for i in range(k):
            name = f"L{i}_{dof}"
            if name in sig:
                ax.plot(t, np.degrees(sig[name]), color=cmap(i / max(k - 1, 1)), lw=1.6,
                        label=f"segment {i}")
        ax.set_ylabel(f"{label} target (°)")
        ax.grid(alpha=0.3)
        for c in range(1, 2):
            ax.axvline(c * g.cycle, color="0.6", ls=":", lw=1)
    axes[0].legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    axes[1].set_xlabel(f"time (s); cycle D = {g.cycle:.3g} s, {g.control_points} control points")
    axes[0].set_title("Controller signals of the left wing (two cycles)")
    fig.tight_layout()
    return fig


# ------------------------------------------------------------------ flight
def _densify(points: np.ndarray, step: float) -> np.ndarray:
    """A polyline resampled about every `step` metres (its corners kept)."""
    out = [points[:1]]
    for a, b in zip(points[:-1], points[1:], strict=True):
        k = max(1, math.ceil(float(np.linalg.norm(b - a)) / step))
        out.append(a + (b - a) * (np.arange(1, k + 1) / k)[:, None])
    return np.vstack(out)


def _inside(points: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """`points` with those outside the box [lo, hi] set to NaN (lines break there)."""
    p = points.copy()
    p[~np.all((p >= lo) & (p <= hi), axis=1)] = np.nan
    return p


def flight_figure(flight: Flight) -> Figure:
    """Top (x-y), side (x-z) and 3D views of where the fuselage flew (a sound
    flight: Flight.sound()); for a brain's flight also the path to follow and
    the target point's track."""
    plt = _pyplot()
    p = flight.position
    r = flight.result
    fig = plt.figure(figsize=(13.5, 4.8), layout="constrained")
    top = fig.add_subplot(1, 3, 1)
    side = fig.add_subplot(1, 3, 2)
    view = fig.add_subplot(1, 3, 3, projection="3d")
    shown = p if flight.path_target is None else np.vstack([p, flight.path_target])
    span = max(float(np.ptp(shown, axis=0).max()), 1.0)
    mid = (shown.max(axis=0) + shown.min(axis=0)) / 2
    half = np.maximum(np.ptp(shown, axis=0) / 2, 0.1 * span) * 1.08
    lo, hi = mid - half, mid + half
    path = target = None
    if flight.path is not None:  # the path as far as the box around the flight shows it
        path = _inside(_densify(flight.path_world, span / 200), lo, hi)
        target = flight.path_target
    sight = None
    if target is not None:  # a few lines of sight from the creature to its target point
        every = max(1, len(p) // 16)
        sight = np.stack([p[::every], target[::every]], axis=1)
    for ax, (i, j), name in ((top, (0, 1), "top"), (side, (0, 2), "side")):
        if path is not None:
            ax.plot(path[:, i], path[:, j], color="tab:blue", lw=2.2, alpha=0.6,
                    label="path", zorder=1)
            ax.scatter(target[:, i], target[:, j], color="tab:red", s=3, alpha=0.35,
                       linewidths=0, label="target point", zorder=2)
            for a, b in sight:
                ax.plot([a[i], b[i]], [a[j], b[j]], color="tab:red", lw=0.6, alpha=0.3,
                        zorder=2)
        sc = ax.scatter(p[:, i], p[:, j], c=flight.time, s=4, cmap="plasma", zorder=3)
        ax.plot(p[:, i], p[:, j], color="0.5", lw=0.6, zorder=3)
        ax.set_title(name)
        ax.grid(alpha=0.3)
    # the path beyond the box around the flight is left out, so the axes fit the flight
    side.set_xlim(lo[0], hi[0])
    side.set_ylim(lo[2], hi[2])
    top.set_xlabel("x forward (m)")
    top.set_ylabel("y left (m)")
    top.set_aspect("equal", adjustable="datalim")
    side.set_xlabel("x forward (m)")
    side.set_ylabel("z altitude (m)")
    if path is not None:
        top.legend(fontsize=7, loc="best")
        view.plot(path[:, 0], path[:, 1], path[:, 2], color="tab:blue", lw=2, alpha=0.7)
        view.scatter(target[:, 0], target[:, 1], target[:, 2], color="tab:red", s=2,
                     alpha=0.35, linewidths=0)
    view.plot(p[:, 0], p[:, 1], p[:, 2], color="tab:purple", lw=1.5)
    view.scatter(*p[0], color="tab:green", s=20, label="start")
    view.scatter(*p[-1], color="tab:red", s=20, label=f"end ({r.end_reason})")
    view.set_xlim(lo[0], hi[0])
    view.set_ylim(lo[1], hi[1])
    view.set_zlim(lo[2], hi[2])
    view.set_xlabel("x (m)")
    view.set_ylabel("y (m)")
    view.set_zlabel("z (m)")
    view.set_box_aspect(None, zoom=0.82)  # room for the axis labels
    view.legend(fontsize=7, loc="upper left")
    fig.colorbar(sc, ax=side, label="time (s)", shrink=0.85)
    title = (f"Flight: {flight.time[-1]:.1f} s, {r.end_reason}, "
             f"{p[-1, 0] - p[0, 0]:.0f} m forward, {p[-1, 2] - p[0, 2]:+.0f} m height change")
    if flight.path is not None:
        title += (f"\npath {flight.path.name!r}: {r.completion:.0%} completed, mean distance "
                  f"{r.mean_path_distance:.1f} m, {r.group.replace('_', ' ')}, "
                  f"path fitness {r.path_fitness:.4g}")
    fig.suptitle(title)
    return fig


# ------------------------------------------------------- network outputs
OUTPUT_WINDOW = 5.0  # s of flight shown by the outputs figure
DOF_STYLE = {("L", "theta"): ("tab:blue", "-"), ("R", "theta"): ("tab:red", "-"),
             ("L", "psi"): ("tab:cyan", "--"), ("R", "psi"): ("tab:orange", "--")}


def output_dofs(creature: Creature, targets: np.ndarray | None = None,
                outputs: np.ndarray | None = None) -> list[int]:
    """Actuators shown by the outputs figure: flap (θ) and sweep (ψ) of one
    segment of both wings — left against right shows how the network steers.
    The segment is the one whose network outputs (scaling and phase, rows ×
    outputs) move the most: what the brain does. When no wing output moves,
    it is the one whose recorded joint targets (rows × DOFs) move the most, and
    the first segment without a recording or when none moves. A glider that
    steers with its tip spars is shown by its tip spars; a flapper that steers
    with its tail by its largest stroke."""
    names = creature.joint_names

    def most_moved(columns_of) -> int | None:
        segment, most, k = None, 0.0, 0
        while f"L{k}_theta" in names:
            dofs = [names.index(f"{side}{k}_{dof}") for side in "LR"
                    for dof in ("theta", "psi") if f"{side}{k}_{dof}" in names]
            moved = columns_of(dofs)
            if moved > most:
                segment, most = k, moved
            k += 1
        return segment

    segment = None
    if outputs is not None and len(outputs):
        segment = most_moved(lambda dofs: float(np.ptp(
            outputs[:, [c for a in dofs for c in (2 * a, 2 * a + 1)]], axis=0).sum()))
    if segment is None and targets is not None and len(targets):
        segment = most_moved(lambda dofs: float(np.ptp(targets[:, dofs], axis=0).sum()))
    segment = segment or 0
    order = (f"L{segment}_theta", f"R{segment}_theta", f"L{segment}_psi", f"R{segment}_psi")
    return [names.index(n) for n in order if n in names]


def output_window(time: np.ndarray, outputs: np.ndarray, dofs: list[int],
                  width: float = OUTPUT_WINDOW) -> tuple[float, float]:
    """The `width` seconds of flight in which the shown wing outputs change
    the most (all of it when shorter)."""
    if time[-1] - time[0] <= width:
        return float(time[0]), float(time[-1])
    cols = [c for a in dofs for c in (2 * a, 2 * a + 1)]
    change = np.zeros(len(time))
    # row 0 holds no output yet (zeros): the first step's jump is no change
    change[2:] = np.abs(np.diff(outputs[1:, cols], axis=0)).sum(axis=1)
    total = np.concatenate([[0.0], np.cumsum(change)])
    ends = np.searchsorted(time, time + width, side="right")
    starts = np.arange(len(time))
    ok = time + width <= time[-1] + 1e-9
    score = np.where(ok, total[ends] - total[starts + 1], -1.0)
    k = int(np.argmax(score))
    return float(time[k]), float(time[k] + width)


def outputs_figure(creature: Creature, flight: Flight, width: float = OUTPUT_WINDOW) -> Figure:
    """The paper's Fig. 15: the network's scaling and phase outputs of a few
    wing DOFs over time above the joint targets they produce, and the tail
    pose in force (tail outputs act every control step); of a brain's sound
    flight (Flight.sound())."""
    plt = _pyplot()
    assert flight.outputs is not None, "a brain's flight"
    time, outputs, targets, tail = flight.time, flight.outputs, flight.joint_target, flight.tail
    dofs = output_dofs(creature, targets, outputs)
    t0, t1 = output_window(time, outputs, dofs, width)
    keep = (time >= t0 - 1e-9) & (time <= t1 + 1e-9)
    t = time[keep]
    fig, axes = plt.subplots(4, 1, figsize=(9, 9.2), sharex=True, layout="constrained",
                             gridspec_kw={"height_ratios": [1, 1, 1.5, 1.1]})
    ax_s, ax_p, ax_q, ax_t = axes
    for a in dofs:
        seg, dof = creature.joint_names[a].rsplit("_", 1)
        color, ls = DOF_STYLE[seg[0], dof]
        label = f"{seg} {'θ flap' if dof == 'theta' else 'ψ sweep'}"
        # row k holds what the network computed during step k-1 (held over it)
        ax_s.plot(t, outputs[keep, 2 * a], color=color, ls=ls, lw=1.4, label=label,
                  drawstyle="steps-pre")
        ax_p.plot(t, outputs[keep, 2 * a + 1], color=color, ls=ls, lw=1.4, label=label,
                  drawstyle="steps-pre")
        ax_q.plot(t, np.degrees(targets[keep, a]), color=color, ls=ls, lw=1.3, label=label)
    ax_s.set_ylabel("scaling output s")
    ax_p.set_ylabel("phase output p")
    for ax in (ax_s, ax_p):
        ax.set_ylim(-1.08, 1.08)
        ax.axhline(0, color="0.4", lw=0.6)
    ax_s.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    ax_q.set_ylabel("joint target (°)")
    ax_q.set_title("resulting joint targets: (1 + s) · amplitude · U(t'), "
                   "t' warped by p", fontsize=9)
    for k, (name, color) in enumerate((("bend", "tab:green"), ("twist", "tab:purple"),
                                       ("spread", "tab:brown"))):
        ax_t.plot(t, np.degrees(tail[keep, k]), color=color, lw=1.4, label=name,
                  drawstyle="steps-pre")
    ax_t.set_ylabel("tail pose (°)")
    ax_t.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    ax_t.set_xlabel("time (s)")
    ax_t.set_xlim(t0, t1)
    for ax in axes:
        ax.grid(alpha=0.3)
    span = f"the whole flight, {time[-1]:.1f} s" if time[-1] - time[0] <= width else \
        f"t = {t0:.1f}–{t1:.1f} s of {time[-1]:.1f} s: the {width:g} s where they change most"
    fig.suptitle(f"Network outputs (top) and resulting controller signals\n{span}")
    return fig


# ----------------------------------------------------------------- history


def fitness_figure(history: dict[str, np.ndarray], population: int | None = None) -> Figure:
    """Best, mean and median fitness per generation, and the aloft fraction
    (with culled and blown-up shares when recorded)."""
    plt = _pyplot()
    gen = history["generation"]
    counts = [c for c in ("aloft", "culled", "blowups") if c in history]
    fig, axes = plt.subplots(2 if counts else 1, 1, figsize=(7.5, 6 if counts else 4),
                             sharex=True, squeeze=False)
    ax = axes[0, 0]
    ax.plot(gen, history["best"], label="best", color="tab:blue", lw=2)
    ax.plot(gen, history["mean"], label="mean", color="tab:orange", lw=1.5)
    if "median" in history:
        ax.plot(gen, history["median"], label="median", color="tab:green", lw=1.2, ls="--")
        lo = np.minimum(history["mean"], history["median"])
        ax.fill_between(gen, lo, history["best"], color="tab:blue", alpha=0.12,
                        label="spread (median/mean to best)")
    ax.set_ylabel("fitness (higher is better)")
    ax.set_title("Fitness over generations")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    if counts:
        ax2 = axes[1, 0]
        colors = {"aloft": "tab:blue", "culled": "tab:gray", "blowups": "tab:red"}
        for c in counts:
            v = history[c] / population if population else history[c]
            ax2.plot(gen, v, label=c, color=colors[c], lw=1.5, marker="." if len(gen) < 40 else "")
        ax2.set_ylabel("fraction of the population" if population else "individuals")
        if population:
            ax2.set_ylim(-0.02, 1.02)
        ax2.legend(fontsize=8)
        ax2.grid(alpha=0.3)
    axes[-1, 0].set_xlabel("generation")
    from matplotlib.ticker import MaxNLocator

    axes[-1, 0].xaxis.set_major_locator(MaxNLocator(integer=True))
    fig.tight_layout()
    return fig


def compare_figure(runs: list[tuple[str, dict[str, np.ndarray], int | None]],
                   stage: str, penalty: float | None = None) -> Figure:
    """Several runs of one stage side by side, one colour a run: the best fitness
    per generation, and below it the aloft fraction (stage 1) or the best
    individual's completion (stage 2, whose fitness is lower-better; values at or
    above `penalty`, eq. 13's P, are left off scale) or its steady sink (a gait
    search, whose cost is lower-better). `runs`: (label, history, population)."""
    plt = _pyplot()
    below = {"stage1": "aloft", "stage2": "best_completion", "gait": "best_sink"}[stage]
    fig, axes = plt.subplots(2, 1, figsize=(7.5, 6), sharex=True)
    colors = plt.get_cmap("tab10" if len(runs) <= 10 else "tab20")
    for k, (label, h, population) in enumerate(runs):
        c = colors(k % colors.N)
        axes[0].plot(h["generation"], h["best"], color=c, lw=1.5, label=label)
        if below in h:
            v = h[below] / population if below == "aloft" and population else h[below]
            axes[1].plot(h["generation"], v, color=c, lw=1.5, label=label)
    better = "higher" if stage == "stage1" else "lower"
    axes[0].set_ylabel(f"best {'cost' if stage == 'gait' else 'fitness'} ({better} is better)")
    title = f"{len(runs)} runs compared"
    if stage == "stage2" and penalty is not None:  # eq. 13's groups would set the scale
        best = {"best": np.concatenate([h["best"] for _, h, _ in runs])}
        span = path_fitness_range(best, penalty)
        if span is not None and (best["best"] >= penalty).any():
            axes[0].set_ylim(*span)
            title += " (generations whose best is penalised: off scale)"
    axes[0].set_title(title)
    if stage == "gait":
        axes[1].set_ylabel("the best's steady sink (m/s)")
    else:
        axes[1].set_ylabel("aloft the whole flight (fraction)" if below == "aloft"
                           else "completion of the best")
        axes[1].set_ylim(-0.02, 1.02)
    axes[1].set_xlabel("generation")
    for ax in axes:
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7, ncol=2 if len(runs) > 5 else 1)
    from matplotlib.ticker import MaxNLocator

    axes[1].xaxis.set_major_locator(MaxNLocator(integer=True))
    fig.tight_layout()
    return fig


def compare_runs(sources: list[str], out: Path, svg: bool = False) -> Path:
    """`patagia plot RUN RUN ...`: compare.png (or .svg) in `out` from the runs'
    history.csv files; the runs must be of one stage."""
    from ..model.config import Config

    runs, stages, penalties = [], set(), []
    names = [Path(s).name for s in sources]
    for src, name in zip(sources, names, strict=True):
        folder = Path(src)
        stage = run_stage(folder) if folder.is_dir() else None
        if stage not in ("stage1", "stage2", "gait"):
            raise InputError(f"{src}: not a run folder (comparing needs run folders, each "
                             "with meta.json and history.csv)")
        stages.add(stage)
        try:
            cfg = Config.load(folder / "config.toml")
            if stage == "stage1":
                population = cfg.ga.population
            elif stage == "gait":
                population = cfg.gait.population
            else:
                population = cfg.stage2.population
                penalties.append(cfg.stage2.penalty_heading)
        except (OSError, ValueError):
            population = None
        label = name if names.count(name) == 1 else src
        runs.append((label, read_history(folder / "history.csv"), population))
    if len(stages) > 1:
        raise InputError(f"cannot compare runs of {' and '.join(sorted(stages))} in one figure")
    out.mkdir(parents=True, exist_ok=True)
    return save_figure(compare_figure(runs, stages.pop(), min(penalties, default=None)),
                       out, "compare", svg)


def path_fitness_range(history: dict[str, np.ndarray],
                       limit: float) -> tuple[float, float] | None:
    """The y range of the path-fitness panel: the best and median values
    below `limit` (the mean of a generation with a few penalised individuals
    is dominated by them, so it does not set the scale); None when there are
    none."""
    v = np.concatenate([history[c] for c in ("best", "median") if c in history])
    v = v[np.isfinite(v) & (v < limit)]
    if not v.size:
        return None
    lo, hi = float(v.min()), float(v.max())
    pad = 0.08 * max(hi - lo, 1e-3 * max(abs(lo), abs(hi)), 1e-9)
    return lo - pad, hi + 4 * pad  # head room for the off-scale triangles


def gait_figure(history: dict[str, np.ndarray], budget: float | None = None,
                failed: float | None = None) -> Figure:
    """A gait search's run (`patagia gait`, stages/gait.py): the cost per
    generation (lower is better; a generation's mean and median shown up to
    `failed`, the cost of a failed flight), and below it the best candidate's
    steady sink and servo power (with the power budget)."""
    plt = _pyplot()
    gen = history["generation"]
    fig, axes = plt.subplots(3, 1, figsize=(7.5, 7.5), sharex=True)
    ax = axes[0]
    ax.plot(gen, history["best"], label="best", color="tab:blue", lw=2)
    ax.plot(gen, np.minimum.accumulate(history["best"]), label="best so far",
            color="black", lw=1, ls=":")
    for key, color in (("median", "tab:green"), ("mean", "tab:orange")):
        if key in history:
            v = history[key] if failed is None else np.where(history[key] < failed,
                                                              history[key], np.nan)
            ax.plot(gen, v, label=key, color=color, lw=1.2, ls="--" if key == "median" else "-")
    ax.set_ylabel("cost (lower is better)")
    ax.set_title("Gait search over generations")
    ax.legend(fontsize=8)
    for ax, key, label, color in ((axes[1], "best_sink", "best's steady sink (m/s)", "tab:blue"),
                                  (axes[2], "best_power", "best's servo power (W/kg)",
                                   "tab:red")):
        if key in history:
            ax.plot(gen, history[key], color=color, lw=1.5, marker="." if len(gen) < 40 else "")
        ax.set_ylabel(label)
    if budget is not None:
        axes[2].axhline(budget, color="gray", lw=1, ls="--", label="budget")
        axes[2].legend(fontsize=8)
    for ax in axes:
        ax.grid(alpha=0.3)
    axes[-1].set_xlabel("generation")
    from matplotlib.ticker import MaxNLocator

    axes[-1].xaxis.set_major_locator(MaxNLocator(integer=True))
    fig.tight_layout()
    return fig


def path_fitness_figure(history: dict[str, np.ndarray], population: int | None = None,
                        penalties: tuple[float, float] = (1e6, 2e6),
                        episode: float | None = None) -> Figure:
    """Stage 2 over generations: best, median and mean path fitness (eq. 12,
    lower is better) on a linear scale set by the best and median values
    below P/10 (a value above it, where heading failures or blow-ups weigh
    in, is a triangle at the top edge); the check time t_c (eq. 14) with the
    best's path completion; and the group sizes of eq. 13."""
    plt = _pyplot()
    from matplotlib.ticker import MaxNLocator, PercentFormatter

    gen = history["generation"]
    penalty, blowup = penalties
    fig, (ax, ax_c, ax_g) = plt.subplots(
        3, 1, figsize=(8.5, 9), sharex=True, layout="constrained",
        gridspec_kw={"height_ratios": [2.2, 1, 1.1]})
    curves = [(c, *style) for c, *style in
              (("best", "tab:blue", "-", 2.0), ("median", "tab:green", "--", 1.3),
               ("mean", "tab:orange", "-", 1.3)) if c in history]
    marker = "." if len(gen) < 40 else ""
    span = path_fitness_range(history, penalty / 10)
    if span is None:  # every best and median penalised: show them as they are
        ax.set_yscale("log")
        top = math.inf
    else:
        ax.set_ylim(*span)
        top = span[1]
    above = False
    rows = {"mean": 0.975, "median": 0.94, "best": 0.905}  # triangles side by side
    for name, color, ls, lw in curves:
        v = history[name]
        label = name + (" (penalties included)" if name == "mean" else "")
        ax.plot(gen, np.where(v <= top, v, np.nan), color=color, ls=ls, lw=lw,
                marker=marker, label=label)
        off = v > top
        if off.any():  # above the scale: a triangle on the top edge
            above = True
            ax.plot(gen[off], np.full(off.sum(), rows[name]), ls="", marker="^",
                    ms=7 if len(gen) < 60 else 4, color=color,
                    transform=ax.get_xaxis_transform(), clip_on=False)
    if "median" in history:
        best, median = history["best"], history["median"]
        ok = median <= top
        ax.fill_between(gen, np.where(ok, best, np.nan), np.where(ok, median, np.nan),
                        color="tab:blue", alpha=0.12, label="best to median (the better half)")
    if above:
        ax.plot([], [], ls="", marker="^", color="0.3",
                label=f"above the scale: penalties weigh in\n(P = {penalty:.0e} heading "
                      f"failure, Q = {blowup:.0e} blow-up)")
    ax.set_ylabel("path fitness (lower is better)")
    ax.set_title("Stage 2: path fitness over generations")
    ax.legend(fontsize=8, loc="best")
    if "check_time" in history:
        ax_c.plot(gen, history["check_time"], color="tab:purple", lw=1.6, marker=marker,
                  label="check time $t_c$")
        if episode:
            ax_c.axhline(episode, color="tab:purple", ls=":", lw=1,
                         label=f"episode ζ = {episode:g} s")
        ax_c.set_ylabel("check time (s)")
        top_c = max(float(np.nanmax(history["check_time"])), episode or 0.0)
        ax_c.set_ylim(0, 1.3 * top_c if top_c > 0 else 1.0)  # legend room
        handles, labels = ax_c.get_legend_handles_labels()
        if "best_completion" in history:
            ax_p = ax_c.twinx()
            ax_p.plot(gen, history["best_completion"], color="tab:gray", lw=1.3, ls="--",
                      marker=marker, label="best's path completion")
            ax_p.set_ylabel("completion")
            ax_p.yaxis.set_major_formatter(PercentFormatter(1.0))
            ax_p.set_yticks([0.0, 0.25, 0.5, 0.75, 1.0])
            ax_p.set_ylim(0, 1.3 * max(1.0, float(np.nanmax(history["best_completion"]))))
            h2, l2 = ax_p.get_legend_handles_labels()
            handles, labels = handles + h2, labels + l2
        ax_c.legend(handles, labels, fontsize=8, loc="upper center", ncols=3)
    groups = [(c, lab, col) for c, lab, col in
              (("survivors", "survivors", "tab:green"),
               ("heading_failures", "heading failures", "tab:orange"),
               ("blowups", "blow-ups", "tab:red")) if c in history]
    if groups:
        bottom = np.zeros(len(gen))
        for c, lab, col in groups:
            ax_g.bar(gen, history[c], bottom=bottom, width=0.85 if len(gen) > 1 else 0.5,
                     color=col, label=lab, linewidth=0)
            bottom = bottom + history[c]
        ax_g.set_ylabel("individuals")
        ax_g.set_ylim(0, (population or float(bottom.max()) or 1.0) * 1.3)  # legend room
        ax_g.yaxis.set_major_locator(MaxNLocator(integer=True))
        ax_g.legend(fontsize=8, loc="upper center", ncols=3)
    ax_g.set_xlabel("generation")
    ax_g.xaxis.set_major_locator(MaxNLocator(integer=True))
    for a in (ax, ax_c, ax_g):
        a.grid(alpha=0.3)
    return fig


# ----------------------------------------------------------------- command


@dataclass
class PlotSource:
    """What `patagia plot` draws: a creature; with a brain also the path it
    flies; the stage-1 history (history.csv of a genome run folder) and the
    stage-2 history (of the stage-2 run folder the brain comes from) when
    there are such folders, each with the config of its run when known."""

    genome: Genome
    brain: Brain | None = None
    path: FlightPath | None = None
    history: Path | None = None
    path_history: Path | None = None
    path_config: Config | None = None


def plot_source(source: str, cfg: Config, brain: str | None = None,
                path: str | None = None) -> PlotSource:
    """Resolve `patagia plot SOURCE [--brain B --path P]`: a genome file, a
    stage-1 run folder, or a stage-2 run folder (its brain on its training
    path unless --brain/--path say otherwise)."""
    from ..model.config import Config
    from ..model.paths import resolve

    src = Path(source)
    if src.is_dir() and run_stage(src) == "stage2":
        b = load_brain(brain or source, cfg)
        hist = src / "history.csv"
        if not hist.exists():
            raise InputError(f"run folder {source} has no history.csv")
        flown = resolve(path, cfg.stage2.path_glide_ratio) if path else trained_path(src, cfg)
        return PlotSource(genome=b.genome, brain=b, path=flown, path_history=hist,
                          path_config=cfg)
    out = PlotSource(genome=load_creature_genome(source, cfg))
    if src.is_dir():
        out.history = src / "history.csv"
        if not out.history.exists():
            raise InputError(f"run folder {source} has no history.csv")
    if brain or path:
        if not brain:
            raise InputError("--path needs --brain (a brain file or stage-2 run folder)")
        b = load_brain(brain, cfg)
        if b.genome.to_dict() != out.genome.to_dict():
            raise InputError(f"brain {brain} was trained for another creature than {source}")
        folder = Path(brain)
        run2 = folder.is_dir() and run_stage(folder) == "stage2"
        if path:
            out.path = resolve(path, cfg.stage2.path_glide_ratio)
        elif run2:
            out.path = trained_path(folder, cfg)
        else:
            raise InputError("--brain needs --path (a built-in path name or a path file)")
        out.brain = b
        if run2 and (folder / "history.csv").exists():
            out.path_history = folder / "history.csv"
            toml = folder / "config.toml"
            out.path_config = Config.load(toml) if toml.exists() else None
    return out


def write_figures(source: str, cfg: Config, out: Path, svg: bool = False,
                  seconds: float | None = None, brain: str | None = None,
                  path: str | None = None) -> list[Path]:
    """Every figure for a genome file or run folder (with a brain on a path:
    the stage-2 figures) into `out`; the paths written."""
    from ..sim.develop import develop
    from ..sim.flight import fly_one

    what = plot_source(source, cfg, brain, path)
    creature = develop(what.genome, cfg)
    steps = None if seconds is None else max(1, round(seconds / cfg.sim.control_dt))
    flown: list[Flight] = []

    def flight() -> Flight:  # flown once for every figure of it; the part before a blow-up
        if not flown:
            flown.append(fly_one(creature, cfg, steps, what.brain, what.path).sound())
        return flown[0]

    figures: dict[str, Any] = {
        "coefficients": lambda: coefficients_figure(cfg),
        "controller": lambda: controller_figure(creature),
        "flight": lambda: flight_figure(flight()),
    }
    if what.brain is not None:
        figures["outputs"] = lambda: outputs_figure(creature, flight())
    if what.history is not None:
        history = read_history(what.history)
        # fractions need the run's own population size, known from its config.toml
        population = cfg.ga.population if (what.history.parent / "config.toml").exists() \
            else None
        if run_stage(what.history.parent) == "gait":
            from ..model.gait import FAILED

            figures["gait"] = lambda: gait_figure(history, cfg.gait.power_budget, FAILED)
        else:
            figures["fitness"] = lambda: fitness_figure(history, population)
    if what.path_history is not None:
        history2 = read_history(what.path_history)
        c2 = what.path_config
        figures["path_fitness"] = lambda: path_fitness_figure(
            history2, population=None if c2 is None else c2.stage2.population,
            penalties=(1e6, 2e6) if c2 is None else
            (c2.stage2.penalty_heading, c2.stage2.penalty_blowup),
            episode=None if c2 is None else c2.stage2.steps * c2.sim.control_dt)
    out.mkdir(parents=True, exist_ok=True)
    return [save_figure(make(), out, name, svg) for name, make in figures.items()]


def polar_figure(results: list) -> Figure:
    """The wind tunnel's polar (`patagia tunnel --plot`): cycle-mean lift over
    weight, thrust (N) and pitching moment (N m) against pitch, one line per
    speed, bars one standard deviation over the cycle; `results` are
    sim/tunnel.py TunnelResults."""
    plt = _pyplot()
    fig, axes = plt.subplots(1, 3, figsize=(13, 4))
    panels = (("lift / weight", lambda r: (r.lift.mean / r.weight, r.lift.std / r.weight)),
              ("thrust, N (negative: drag)", lambda r: (r.thrust.mean, r.thrust.std)),
              ("pitching moment, N m (nose up)",
               lambda r: (r.pitching_moment.mean, r.pitching_moment.std)))
    for speed in sorted({r.speed for r in results}):
        row = sorted((r for r in results if r.speed == speed), key=lambda r: r.pitch)
        pitch = [r.pitch for r in row]
        for ax, (_, value) in zip(axes, panels, strict=True):
            mean, std = np.array([value(r) for r in row]).T
            ax.errorbar(pitch, mean, yerr=std, marker="o", capsize=3, label=f"{speed:g} m/s")
    for ax, (label, _) in zip(axes, panels, strict=True):
        ax.axhline(0.0, color="0.7", lw=0.8)
        ax.set_xlabel("pitch, deg (nose up)")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    axes[0].legend(title="speed")
    fig.suptitle("wind tunnel: cycle means (bars: std over the cycle)")
    fig.tight_layout()
    return fig


def save_figure(fig: Figure, out: Path, name: str, svg: bool = False) -> Path:
    """Write `fig` as out/NAME.png (or .svg), atomically, then close it."""
    p = out / f"{name}.{'svg' if svg else 'png'}"
    try:
        with atomic_open(p, "wb") as f:
            fig.savefig(f, dpi=130, format="svg" if svg else "png")
    finally:
        _pyplot().close(fig)
    return p
