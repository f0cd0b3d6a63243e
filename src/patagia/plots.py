"""`patagia plot`: figures of a creature or a run folder with matplotlib (Agg):
the lift and drag coefficients (the paper's Fig. 8), the controller signals
(Fig. 6), the flown trajectory, and a run's fitness over generations."""

from __future__ import annotations

import argparse
import csv
import math
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from matplotlib.figure import Figure

    from .config import Config
    from .develop import Creature

FIGURES = ("coefficients", "controller", "trajectory")  # for every creature
RUN_FIGURES = ("fitness",)                                # for a run folder
HISTORY_REQUIRED = ("generation", "best", "mean")


def _pyplot() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


# ------------------------------------------------------------ coefficients
def coefficient_curves(cfg: Config, n: int = 721) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """alpha (rad) over (-pi, pi] and _core.coefficients' (cl, cd) there."""
    from . import _core
    from .episode import aero_params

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
    from . import _core

    g = creature.genome
    t = np.linspace(0.0, cycles * g.cycle, n)
    out: dict[str, np.ndarray] = {}
    for a, name in enumerate(creature.joint_names):
        seg, dof = name.rsplit("_", 1)
        s = g.segments[int(seg[1:])]
        pts = np.ascontiguousarray(s.theta_controller if dof == "theta" else s.psi_controller,
                                   dtype=np.float64)
        out[name] = creature.amplitudes[a] * np.array(
            [_core.controller(pts, g.cycle, float(x)) for x in t])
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


# -------------------------------------------------------------- trajectory
@dataclass
class Trajectory:
    """A flown path: time (T,), position (T, 3) of the fuselage, and how it ended."""

    time: np.ndarray
    position: np.ndarray
    end_reason: str


def fly_trajectory(creature: Creature, cfg: Config, steps: int | None = None) -> Trajectory:
    from .episode import episode_settings, fly

    result = fly([creature], episode_settings(cfg, steps=steps, record=True))[0]
    if result.error or result.recording is None:
        raise RuntimeError(f"simulation failed: {result.error or 'no recording'}")
    rec = result.recording
    return Trajectory(time=np.asarray(rec["time"]), position=np.asarray(rec["qpos"])[:, :3],
                      end_reason=result.end_reason)


def trajectory_figure(traj: Trajectory) -> Figure:
    """Top (x-y), side (x-z) and 3D views of the fuselage's path."""
    plt = _pyplot()
    p = traj.position
    fig = plt.figure(figsize=(13.5, 4.6), layout="constrained")
    top = fig.add_subplot(1, 3, 1)
    side = fig.add_subplot(1, 3, 2)
    view = fig.add_subplot(1, 3, 3, projection="3d")
    span = max(float(np.ptp(p, axis=0).max()), 1.0)
    sc = top.scatter(p[:, 0], p[:, 1], c=traj.time, s=4, cmap="plasma")
    top.plot(p[:, 0], p[:, 1], color="0.5", lw=0.6)
    top.set_xlabel("x forward (m)")
    top.set_ylabel("y left (m)")
    top.set_title("top")
    top.set_aspect("equal", adjustable="datalim")
    side.scatter(p[:, 0], p[:, 2], c=traj.time, s=4, cmap="plasma")
    side.plot(p[:, 0], p[:, 2], color="0.5", lw=0.6)
    side.set_xlabel("x forward (m)")
    side.set_ylabel("z altitude (m)")
    side.set_title("side")
    view.plot(p[:, 0], p[:, 1], p[:, 2], color="tab:purple", lw=1.5)
    view.scatter(*p[0], color="tab:green", s=20, label="start")
    view.scatter(*p[-1], color="tab:red", s=20, label=f"end ({traj.end_reason})")
    for axis, k in ((view.set_xlim, 0), (view.set_ylim, 1), (view.set_zlim, 2)):
        mid = (p[:, k].max() + p[:, k].min()) / 2
        half = max(float(np.ptp(p[:, k])) / 2, 0.1 * span)
        axis(mid - half, mid + half)
    view.set_xlabel("x (m)")
    view.set_ylabel("y (m)")
    view.set_zlabel("z (m)")
    view.set_box_aspect(None, zoom=0.82)  # room for the axis labels
    view.legend(fontsize=7, loc="upper left")
    for ax in (top, side):
        ax.grid(alpha=0.3)
    fig.colorbar(sc, ax=side, label="time (s)", shrink=0.85)
    fig.suptitle(f"Flight: {traj.time[-1]:.1f} s, {traj.end_reason}, "
                 f"{p[-1, 0] - p[0, 0]:.0f} m forward, {p[-1, 2] - p[0, 2]:+.0f} m altitude")
    return fig


# ----------------------------------------------------------------- history
def read_history(path: Path) -> dict[str, np.ndarray]:
    """history.csv as numeric columns; missing required columns are an error."""
    from .cli import UsageError

    try:
        with open(path, newline="") as f:
            rows = list(csv.DictReader(f))
    except OSError as e:
        raise UsageError(f"cannot read {path}: {e.strerror or e}") from None
    if not rows:
        raise UsageError(f"{path} has no generations yet")
    header = list(rows[0].keys())
    missing = [c for c in HISTORY_REQUIRED if c not in header]
    if missing:
        raise UsageError(f"{path}: missing column(s) {', '.join(missing)}; expected "
                         f"{', '.join(HISTORY_REQUIRED)}")
    out: dict[str, np.ndarray] = {}
    for c in header:
        try:
            out[c] = np.array([float(r[c]) for r in rows])
        except (TypeError, ValueError):
            if c in HISTORY_REQUIRED:
                raise UsageError(f"{path}: column {c} has a non-number") from None
    return out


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


# ----------------------------------------------------------------- command
def run_config(source: str, args: argparse.Namespace) -> Config:
    """The config of a run folder (its config.toml) unless --config is given;
    --set overrides apply on top."""
    from .cli import _config
    from .config import Config

    toml = Path(source) / "config.toml"
    if Path(source).is_dir() and toml.exists() and not getattr(args, "config", None):
        cfg = Config.load(toml)
        cfg.apply_overrides(getattr(args, "set", None) or [])
        return cfg
    return _config(args)


def write_figures(source: str, cfg: Config, out: Path, svg: bool = False,
                  seconds: float | None = None) -> list[Path]:
    """Every figure for a genome file or run folder into `out`; the paths written."""
    from .cli import UsageError, load_creature_genome
    from .develop import develop

    genome = load_creature_genome(source, cfg)
    creature = develop(genome, cfg)
    steps = None if seconds is None else max(1, round(seconds / cfg.sim.control_dt))
    figures: dict[str, Any] = {
        "coefficients": lambda: coefficients_figure(cfg),
        "controller": lambda: controller_figure(creature),
        "trajectory": lambda: trajectory_figure(fly_trajectory(creature, cfg, steps)),
    }
    src = Path(source)
    if src.is_dir():
        hist = src / "history.csv"
        if not hist.exists():
            raise UsageError(f"run folder {source} has no history.csv")
        history = read_history(hist)
        # fractions need the run's own population size, known from its config.toml
        population = cfg.ga.population if (src / "config.toml").exists() else None
        figures["fitness"] = lambda: fitness_figure(history, population)
    out.mkdir(parents=True, exist_ok=True)
    plt = _pyplot()
    written = []
    for name, make in figures.items():
        fig = make()
        path = out / f"{name}.{'svg' if svg else 'png'}"
        tmp = path.with_name(path.stem + ".tmp" + path.suffix)
        fig.savefig(tmp, dpi=130, format="svg" if svg else "png")
        plt.close(fig)
        tmp.replace(path)
        written.append(path)
    return written


def cmd_plot(args: argparse.Namespace) -> int:
    from .cli import UsageError

    src = Path(args.genome)
    if not src.exists():
        raise UsageError(f"no such genome file or run folder: {args.genome}")
    if args.seconds is not None and not args.seconds > 0:
        raise UsageError(f"--seconds {args.seconds}: expected a positive number")
    out = Path(args.output) if args.output else \
        (src / "plots" if src.is_dir() else src.with_name(src.stem + "-plots"))
    if out.exists() and not out.is_dir():
        raise UsageError(f"-o {out}: exists and is not a folder")
    cfg = run_config(args.genome, args)
    for p in write_figures(args.genome, cfg, out, svg=args.svg, seconds=args.seconds):
        print(f"wrote {p}")
    return 0


def register_cli(subparsers: Any, common: Any) -> None:
    p = subparsers.add_parser(
        "plot", help="figures: lift/drag coefficients, controller signals, trajectory, "
                     "fitness history")
    p.add_argument("genome", metavar="RUN_OR_GENOME", help="genome JSON file or run folder")
    p.add_argument("-o", "--output", metavar="DIR",
                   help="output folder (default: RUN/plots or GENOME-plots next to the genome)")
    p.add_argument("--svg", action="store_true", help="write SVG instead of PNG")
    p.add_argument("--seconds", type=float,
                   help="flight length of the trajectory (default: 500 steps = 25 s)")
    common(p)
    p.set_defaults(func=cmd_plot)
