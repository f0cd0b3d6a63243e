"""Stage 2: evolve the weights of a feed-forward network on top of a frozen
stage-1 creature so that it follows a path (paper: Combining Controllers with
Neural Network, Learning for Given Trajectory; DESIGN.md §2.6).

Fitness is eq. 12 (lower is better) with the groups of eq. 13 and the check
time of eq. 14. The driver is a config, a run folder and an evaluator in, a
result out: each generation it asks the optimiser (`stage2.optimizer`: the
paper's GA on weight vectors, `search.vector_ga.VectorGA`, or CMA-ES,
`search.cmaes.CMAES`) for candidates, flies them on the generation's paths
through the evaluator (`sim.evaluate.PathEvaluator`: local threads or Ray),
scores them (`objective`) and tells the optimiser. Every finished generation
is checkpointed with the optimiser's state, so `patagia train --resume`
continues a killed run exactly."""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..model.brain import Brain, BrainError, Layout
from ..model.config import Config, Stage2Config
from ..model.curriculum import Phase, phase_at, phases
from ..model.genome import Genome
from ..model.paths import FOLLOWED, FlightPath, generation_paths, resolve, validation_paths
from ..model.structured import N_PARAMS_BEFORE_RATE, full_params, law_weights, start_params
from ..model.trim import Trim, stage2_settings
from ..runs import RunDir, RunDirError, check_rng_state, read_train_meta, read_trim, write_atomic
from ..search.cmaes import CMAES
from ..search.ga import Breeding
from ..search.optimizer import Optimizer, best_index
from ..search.vector_ga import VectorGA
from ..sim.evaluate import Evaluation, Evaluator, PathEvaluator
from ..sim.trim import measure_trim
from .progress import Progress

STAGE = "stage2"
HISTORY_COLUMNS = ["generation", "best", "mean", "median", "survivors", "heading_failures",
                   "blowups", "check_time", "best_completion", "best_mean_distance", "seconds"]
# the GA's breeding keys, in [stage2] as in [ga] (runs before [stage2] had them used [ga]'s)
BREEDING_KEYS = ("elite", "copy", "crossover", "graft", "random", "tournament")


# ----------------------------------------------------------- check time
def next_check_time(current: float, survivors: int, population: int, period: float,
                    alpha: float) -> float:
    """eq. 14, never decreasing: t_c = ζ·[(1 − α)·S/M + α]."""
    return max(current, period * ((1.0 - alpha) * survivors / population + alpha))


# -------------------------------------------------------------- scoring
def objective(ev: Evaluation, st: Stage2Config, tail_motion: np.ndarray | None = None
              ) -> np.ndarray:
    """What the optimizer minimises (config `stage2.objective`): eq. 12-13's
    path fitness, or mean distance - completion_weight x completion with the
    blow-up penalty Q kept; plus stage2.tail_motion_weight x `tail_motion`
    (each candidate's, `tail_motion`) when that weight is not zero."""
    if st.objective == "paper":
        score = ev.fitness
    else:
        blown = np.array([g == "blowup" for g in ev.groups], dtype=np.float64)
        score = ev.mean_distance - st.completion_weight * ev.completion \
            + st.penalty_blowup * blown
    if st.tail_motion_weight > 0 and tail_motion is not None:
        score = score + st.tail_motion_weight * tail_motion
    return score


def tail_motion(results: list, n_paths: int) -> np.ndarray:
    """Each candidate's mean tail motion a control step, degrees of bend plus
    twist, over its flights (recorded; those of one candidate together)."""
    motion = []
    for r in results:
        pose = np.degrees(np.asarray(r.recording["tail_pose"])[1:, :2])
        motion.append(float(np.abs(np.diff(pose, axis=0)).sum(axis=1).mean())
                      if len(pose) > 1 else 0.0)
    return np.asarray(motion).reshape(-1, n_paths).mean(axis=1)


# ------------------------------------------------------------------ trim
# the longest random path (random_path's default length, difficulty 0.5): the
# 99th percentile of 300 draws is 3.18 km, the longest 3.22 km
RANDOM_PATH_LENGTH = 3300.0
# the start roll under which a genome file's trim is measured: stage 1's
# (model/config.py PRESETS), so spiral stability means the same as in trim.json
TRIM_ROLL_RATE = 0.5


def creature_trim(source: str, genome: Genome, cfg: Config) -> tuple[Trim, str]:
    """The trim of the creature `train --creature source` names, and where it
    comes from: a stage-1 run folder's trim.json, or (a genome file, a run made
    before trims were recorded) measured now under `cfg` with stage 1's start
    roll."""
    folder = Path(source)
    if folder.is_dir():
        trim = read_trim(folder)
        if trim is not None:
            return trim, f"{folder / 'trim.json'}"
    at = Config.from_dict(cfg.to_dict())
    at.sim.roll_rate = TRIM_ROLL_RATE
    return measure_trim(genome, at), "measured"


def trim_settings(cfg: Config, trim: Trim, paths_spec: str, given: set[str]
                  ) -> dict[str, Any]:
    """The settings stage2.from_trim takes from `trim` (model/trim.py) for a run
    on `paths_spec` (its curriculum's paths included), leaving out the keys in
    `given` (the user's own --set and --config keys win)."""
    st = cfg.stage2
    length = 0.0
    for phase in phases(paths_spec, st.generations, st.curriculum):
        for spec in phase.paths:
            length = max(length, RANDOM_PATH_LENGTH if spec.startswith("random:")
                         else resolve(spec, st.path_glide_ratio).length)
    settings = stage2_settings(trim, length, cfg.sim.control_dt)
    return {k: v for k, v in settings.items() if k not in given}


# ------------------------------------------------------------ optimiser
def make_optimizer(st: Stage2Config, x0: np.ndarray, seed: int, sigma: float = 1.0
                   ) -> Optimizer:
    """The optimiser of `stage2.optimizer`, starting from `x0` (weights, or the
    structured law's parameters): the GA's first individual and the centre of
    its random ones (the zero vector reproduces the stage-1 gait exactly: a
    sound start), or CMA-ES's mean, with step size `sigma` x stage2.cmaes_sigma."""
    if st.optimizer == "cmaes":
        return CMAES(x0, st.cmaes_sigma * sigma, st.population, seed)
    return VectorGA(x0, st.population, seed, Breeding.from_config(st), st.init_scale,
                    st.mutation_rate, st.mutation_scale, st.crossover_points)


# ------------------------------------------------------------- run folder
@dataclass
class _Run:
    """What a run trains with: its folder, config, creature, paths, seed and
    start weights, and its last checkpoint (None for a new run)."""

    folder: RunDir
    cfg: Config
    genome: Genome
    paths_spec: str
    seed: int
    flight_path: FlightPath | None  # the training path, or None for random:K
    start: np.ndarray | None        # the search's start: --init's weights or law parameters
    checkpoint: dict[str, Any] | None
    plan: list[Phase]               # the curriculum's phases (one without it)


def _new_run(cfg: Config, genome: Genome, paths_spec: str, out: str, seed: int,
             overwrite: bool, flight_path: FlightPath | None, init: Brain | None,
             notes: dict[str, Any]) -> _Run:
    st = cfg.stage2
    if not paths_spec.startswith("random:"):
        generation_paths(paths_spec, cfg, seed, 0)  # refuse a bad path before touching `out`
    layout = Layout.for_genome(genome, st.hidden_ratio)
    if init is not None:  # and a brain that does not fit
        _check_init(init, genome, layout)
    start = _start(st, genome, layout, init)  # and a start the search cannot use
    plan = phases(paths_spec, st.generations, st.curriculum)
    folder = RunDir.create(out, STAGE, seed, overwrite=overwrite, lock=True)  # ours until unlock()
    write_atomic(folder.path / "config.toml", cfg.dumps())
    meta: dict[str, Any] = {"genome": genome.to_dict(), "paths": paths_spec, "seed": seed,
                            "optimizer": st.optimizer, "search": st.search,
                            "phases": [p.to_dict() for p in plan], **notes}
    if start is not None:
        meta["init"] = [float(x) for x in start]
    if not paths_spec.startswith("random:"):
        flight_path = flight_path or resolve(paths_spec, st.path_glide_ratio)
        meta["path"] = flight_path.to_dict()
    write_atomic(folder.path / "train.json", json.dumps(meta, indent=1) + "\n")
    start = None if start is None else np.array(meta["init"], dtype=np.float64)
    return _Run(folder, cfg, genome, paths_spec, seed, flight_path, start, None, plan)


def _start(st: Stage2Config, genome: Genome, layout: Layout, init: Brain | None
           ) -> np.ndarray | None:
    """Where the search starts (None: the zero network): --init's weights, or
    its structured parameters for the structured search, or the structured
    start (stage2.init)."""
    if st.search == "structured":
        if st.init != "structured":
            raise BrainError("stage2.search = 'structured' starts from the structured "
                             "network: it needs stage2.init = 'structured'")
        law_weights(start_params(), genome, layout)  # refuse a network too small for it
        if init is None:
            return start_params()
        if init.law is None:
            raise BrainError("--init: that brain has no structured parameters (it was not "
                             "trained by the structured search): train on with --set "
                             "stage2.search=full --set stage2.optimizer=ga")
        return full_params(init.law)  # a law from before the bearing rate goes on at r = 0
    if init is not None:
        return init.weights
    if st.init == "structured":
        return law_weights(start_params(), genome, layout)
    return None


def _resumed_run(out: str) -> _Run:
    folder = RunDir.open(out, STAGE, lock=True)  # ours until unlock()
    # None: killed during generation 0, which starts again as it started (the seed fixes it)
    checkpoint, warnings = folder.resume_checkpoint(STAGE)
    for w in warnings:
        print(f"patagia: warning: {w}; using the previous checkpoint")
    cfg = _run_config(folder.path / "config.toml")
    meta = read_train_meta(folder.path)
    genome = Genome.from_dict(meta["genome"], cfg.genome)
    flight_path = None
    if "path" in meta:  # the training path as it was when the run started
        flight_path = FlightPath(meta["path"]["name"], np.array(meta["path"]["waypoints"]))
    start = np.array(meta["init"], dtype=np.float64) if "init" in meta else None
    try:  # runs made before the curriculum: one phase
        plan = [Phase.from_dict(p) for p in meta["phases"]] if "phases" in meta else \
            [Phase((meta["paths"],), 0, 1.0)]
        if not plan or plan[0].start != 0:
            raise ValueError("the first phase must start at generation 0")
    except (KeyError, TypeError, ValueError) as e:
        raise RunDirError(f"{folder.path / 'train.json'}: phases are not a curriculum: "
                          f"{e}") from None
    return _Run(folder, cfg, genome, meta["paths"], meta["seed"], flight_path, start,
                checkpoint, plan)


def _run_config(path: Path) -> Config:
    """The config.toml of a stage-2 run folder. Runs made before `[stage2]` had
    the GA's breeding keys bred with `[ga]`'s: those stand in for the missing
    keys, so such a run resumes as it was started."""
    doc = _read_toml(path)
    stage2, ga = doc.setdefault("stage2", {}), doc.get("ga", {})
    if isinstance(stage2, dict) and isinstance(ga, dict):
        for key in BREEDING_KEYS:
            if key not in stage2 and key in ga:
                stage2[key] = ga[key]
    return Config.from_dict(doc, where=str(path))


def _optimizer_state(checkpoint: dict[str, Any]) -> dict[str, Any]:
    """The optimiser's part of a checkpoint. Checkpoints written before the
    optimisers kept their own state held its fields at the top level."""
    if "optimizer" in checkpoint:
        return checkpoint["optimizer"]
    return {"best_x": checkpoint["best_weights"], "best_f": checkpoint["best_fitness"],
            "best_stale": checkpoint.get("best_stale", False),
            "population": checkpoint["population"], "rng": checkpoint["rng"],
            "fitness_log": checkpoint.get("fitness_log", [])}


# ------------------------------------------------------------------ driver
def train(cfg: Config, genome: Genome, paths_spec: str, out: str, seed: int = 0,
          workers: int = 1, resume: bool = False, overwrite: bool = False,
          progress: bool = True, flight_path: FlightPath | None = None,
          evaluator: Evaluator | None = None, init: Brain | None = None,
          notes: dict[str, Any] | None = None) -> dict[str, Any]:
    """Run (or resume) stage 2 into run folder `out`; returns a summary (the
    best fitness, the generations run, the history).

    The flights go through `evaluator` (any `sim.evaluate.Evaluator`, e.g. a
    `RayEvaluator`; default: `workers` local threads). `init` (a brain of this
    creature and layout) is the start point instead of the zero vector or the
    structured start (stage2.init). With stage2.curriculum the run goes through
    the phases of `model.curriculum`; with stage2.search = "structured" the
    optimizer searches the structured law's parameters (model/structured.py).
    `notes` (plain data: the trim and the settings derived from it) go into
    train.json. On resume the run folder's config, creature, paths and seed
    are used, not the arguments."""
    r = _resumed_run(out) if resume else \
        _new_run(cfg, genome, paths_spec, out, seed, overwrite, flight_path, init, notes or {})
    cfg, st, genome, run = r.cfg, r.cfg.stage2, r.genome, r.folder
    trainer = PathEvaluator(cfg, genome, workers, evaluator)
    layout = trainer.layout
    structured = st.search == "structured"
    dims = len(start_params()) if structured else layout.n_weights
    if structured and resume and r.start is not None and \
            r.start.shape == (N_PARAMS_BEFORE_RATE,):
        dims = N_PARAMS_BEFORE_RATE  # a run begun before the bearing rate goes on without it
    x0 = np.zeros(dims) if r.start is None else r.start
    if x0.shape != (dims,):
        raise RunDirError(f"{run.path / 'train.json'}: init has {x0.size} values, "
                          f"expected {dims}")

    def weights(x: np.ndarray) -> np.ndarray:
        return law_weights(x, genome, layout) if structured else x

    def brain(x: np.ndarray) -> Brain:
        return Brain(genome, layout, weights(x), config=cfg.to_dict(),
                     law=np.asarray(x) if structured else None)

    period = st.steps * cfg.sim.control_dt
    if r.checkpoint is None:
        generation, check_time, history = 0, st.check_alpha * period, []
        phase = 0
    else:
        phase = _checkpoint_phase(r.checkpoint, r.plan, run.path)
        x0 = _phase_start(r.checkpoint, x0, dims, run.path)
    opt = make_optimizer(st, x0, r.seed, r.plan[phase].sigma)
    if r.checkpoint is not None:
        generation, check_time, history = _restore(r.checkpoint, opt, run.path)

    def paths_of(generation: int) -> list[FlightPath]:
        specs = r.plan[phase_at(r.plan, generation)].paths
        if specs == (r.paths_spec,) and r.flight_path is not None:
            return [r.flight_path]
        return [p for spec in specs for p in generation_paths(spec, cfg, r.seed, generation)]

    flights = st.population * len(paths_of(generation))  # per generation (the first's)
    with Progress("stage 2", st.generations, st.generations * flights, enabled=progress,
                  done=generation * flights) as bar:
        while generation < st.generations:
            if phase_at(r.plan, generation) != phase:  # the next phase, from this one's best
                x0 = _phase_best(opt, r.plan[phase])
                phase = phase_at(r.plan, generation)
                opt = make_optimizer(st, x0, r.seed + phase, r.plan[phase].sigma)
            t0 = time.perf_counter()
            candidates = opt.ask()
            paths = paths_of(generation)
            record = st.tail_motion_weight > 0
            ev, results = trainer.evaluate([weights(x) for x in candidates], paths, check_time,
                                           record=record)
            bar.advance(len(candidates) * len(paths), generation)
            score = objective(ev, st, tail_motion(results, len(paths)) if record else None)
            i = best_index(score)
            row = {"generation": generation, "best": float(score[i]),
                   "mean": float(np.mean(score)), "median": float(np.median(score)),
                   "survivors": ev.groups.count("survivor"),
                   "heading_failures": ev.groups.count("heading_failure"),
                   "blowups": ev.groups.count("blowup"), "check_time": check_time,
                   "best_completion": float(ev.completion[i]),
                   "best_mean_distance": float(ev.mean_distance[i]),
                   "seconds": round(time.perf_counter() - t0, 3)}
            history.append(row)
            brain(candidates[i]).save(run.generation_path(generation))
            opt.tell(candidates, score)
            new_check = next_check_time(check_time, row["survivors"], len(candidates), period,
                                        st.check_alpha)
            if new_check > check_time and st.objective == "paper":
                # a stricter check: a best found under the old one may fail it, so the
                # next generation's best takes over (the GA re-flies its elites anyway);
                # the distance objective does not depend on the check
                opt.objective_changed()
            check_time = new_check
            generation += 1
            run.write_history(HISTORY_COLUMNS, history)
            run.write_checkpoint(STAGE, {"generation": generation, "check_time": check_time,
                                         "history": history, "optimizer": opt.state(),
                                         "phase_start": [float(v) for v in x0]})
            bar.generation_done(generation - 1, _summary(row), row["seconds"])
    best_x, best_f = opt.best
    validation = None
    if st.validation_paths > 0 and _random_phase(r.plan[-1]) and generation > 0:
        best_x, validation = _validate(opt, run, r.plan[-1], generation, cfg, r.seed, trainer,
                                       weights, check_time, structured)
        best_f = validation["kept"]["score"]
        write_atomic(run.path / "validation.json", json.dumps(validation, indent=1) + "\n")
    brain(best_x).save(run.path / "best.json")
    from ..sim.develop import export_mjcf

    write_atomic(run.path / "best.xml", export_mjcf(genome, cfg))
    run.unlock()
    return {"best_fitness": best_f, "generations": generation, "history": history,
            "validation": validation}


# the bests of this many last generations (of the last phase) are validated
VALIDATION_GENERATIONS = 30


def _random_phase(phase: Phase) -> bool:
    return any(p.startswith("random:") for p in phase.paths)


def _validate(opt: Optimizer, run: RunDir, last: Phase, generation: int, cfg: Config,
              seed: int, trainer: PathEvaluator, weights, check_time: float,
              structured: bool) -> tuple[np.ndarray, dict[str, Any]]:
    """The brain a run on random paths keeps (stage2.validation_paths): of the
    last VALIDATION_GENERATIONS generations' bests (their files), CMA-ES's mean
    and the search's best, the one whose objective is lowest on the validation
    paths (`paths.validation_paths`, drawn from seeds no training or held-out
    path uses). Each generation's best was judged on only that generation's K
    paths, so the search's best is partly the luck of its draw. Returns its
    parameters and the report written to validation.json."""
    st = cfg.stage2
    names, xs = [], []
    for g in range(max(last.start, generation - VALIDATION_GENERATIONS), generation):
        try:
            b = Brain.load(run.generation_path(g))
        except BrainError as e:
            raise RunDirError(f"{e} (needed to validate the run's last generations)") from None
        x = b.law if structured else b.weights
        if x is None or x.shape != opt.best[0].shape:
            raise RunDirError(f"{run.generation_path(g)}: not a brain of this run's search")
        names.append(f"generation {g}")
        xs.append(x)
    if isinstance(opt, CMAES):
        names.append("mean")
        xs.append(opt.mean)
    names.append("best")
    xs.append(opt.best[0])
    paths = validation_paths(cfg, seed, st.validation_paths)
    record = st.tail_motion_weight > 0
    ev, results = trainer.evaluate([weights(x) for x in xs], paths, check_time, record=record)
    score = objective(ev, st, tail_motion(results, len(paths)) if record else None)
    completed = np.array([r.completion >= FOLLOWED for r in results]
                         ).reshape(len(xs), len(paths)).sum(axis=1)
    rows = [{"candidate": n, "score": float(score[i]), "completed": int(completed[i]),
             "completion": float(ev.completion[i]), "mean_distance": float(ev.mean_distance[i])}
            for i, n in enumerate(names)]
    i = best_index(score)
    return np.asarray(xs[i], dtype=np.float64), {
        "paths": len(paths), "seeds": f"[{seed}, i, 3], i = 0..{len(paths) - 1}",
        "check_time": check_time, "kept": rows[i], "candidates": rows}


def _phase_best(opt: Optimizer, phase: Phase) -> np.ndarray:
    """Where the next phase starts: this one's best; on random paths, where each
    generation flies other paths, CMA-ES's mean instead of one lucky draw."""
    if isinstance(opt, CMAES) and _random_phase(phase):
        return opt.mean
    return opt.best[0]


def _checkpoint_phase(checkpoint: dict[str, Any], plan: list[Phase], folder: Path) -> int:
    """The phase of a checkpoint's last finished generation (its optimizer's)."""
    generation = checkpoint.get("generation")
    if not (isinstance(generation, int) and not isinstance(generation, bool)
            and generation >= 0):
        raise RunDirError(f"checkpoint in {folder}: generation {generation!r} is not a "
                          "generation count")
    return phase_at(plan, max(generation - 1, 0))


def _phase_start(checkpoint: dict[str, Any], x0: np.ndarray, dims: int, folder: Path
                 ) -> np.ndarray:
    """The start of the phase a checkpoint's optimizer began at (checkpoints of
    runs before the curriculum: the run's start)."""
    if "phase_start" not in checkpoint:
        return x0
    x = checkpoint["phase_start"]
    if not (isinstance(x, list) and len(x) == dims and all(
            isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)
            for v in x)):
        raise RunDirError(f"checkpoint in {folder}: phase_start is not {dims} finite numbers")
    return np.array(x, dtype=np.float64)


def _restore(checkpoint: dict[str, Any], opt: Optimizer, folder: Path
             ) -> tuple[int, float, list[dict[str, Any]]]:
    """(generation, check time, history) of a checkpoint, and `opt` set to its state."""
    try:
        state = _optimizer_state(checkpoint)
        if not isinstance(state, dict):
            raise TypeError("the optimizer's state is not an object")
        if "rng" in state:
            check_rng_state(state["rng"], folder)
        opt.restore(state)
        generation, check_time = checkpoint["generation"], checkpoint["check_time"]
        history = [dict(h) for h in checkpoint["history"]]
    except (KeyError, TypeError, ValueError, IndexError, OverflowError, AssertionError) as e:
        raise RunDirError(f"checkpoint in {folder} does not match this run: {e}") from None
    if not (isinstance(generation, int) and not isinstance(generation, bool)
            and generation >= 0 and len(history) == generation):
        raise RunDirError(f"checkpoint in {folder} is inconsistent (generation and history "
                          "disagree)")
    if not (isinstance(check_time, int | float) and not isinstance(check_time, bool)
            and math.isfinite(check_time) and check_time >= 0):
        raise RunDirError(f"checkpoint in {folder}: check_time {check_time!r} is not a time")
    if not all(set(HISTORY_COLUMNS) <= h.keys() for h in history):
        raise RunDirError(f"checkpoint in {folder}: a history row lacks one of "
                          f"{', '.join(HISTORY_COLUMNS)}")
    return generation, float(check_time), history


def _summary(row: dict[str, Any]) -> str:
    """A finished generation as the progress output shows it."""
    return (f"best {row['best']:.4g} mean {row['mean']:.4g} survivors {row['survivors']} "
            f"completion {row['best_completion']:.0%} t_c {row['check_time']:.1f}s")


def _check_init(init: Brain, genome: Genome, layout) -> None:
    if init.genome.to_dict() != genome.to_dict():
        raise BrainError("--init: that brain was trained for another creature")
    if init.layout != layout:
        raise BrainError(f"--init: that brain has H={init.layout.n_hidden} hidden neurons, "
                         f"this run's stage2.hidden_ratio gives H={layout.n_hidden}")


def _read_toml(path: Path) -> dict:
    import tomllib

    try:
        return tomllib.loads(path.read_text())
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as e:
        raise RunDirError(f"{path} is unreadable: {e}") from None


