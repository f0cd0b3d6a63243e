"""Stage 2: evolve the weights of a feed-forward network on top of a frozen
stage-1 creature so that it follows a path (paper: Combining Controllers with
Neural Network, Learning for Given Trajectory; DESIGN.md §2.6).

Fitness is eq. 12 (lower is better) with the groups of eq. 13 and the check
time of eq. 14; the optimizer is the paper's GA (ga.py, on weight vectors
with 1-4 point crossover) or CMA-ES (`cma`)."""

from __future__ import annotations

import json
import math
import time
from pathlib import Path
from typing import Any

import numpy as np

from ..model.brain import Brain, BrainError, Layout
from ..model.config import Config
from ..model.genome import Genome
from ..model.paths import FlightPath, generation_paths, resolve
from ..runs import RunDir, RunDirError, write_atomic
from ..search import ga
from ..sim.evaluate import Evaluation, PathEvaluator

STAGE = "stage2"
DIAGONAL_CMA_ABOVE = 500  # weights: above this CMA-ES adapts only a diagonal covariance
HISTORY_COLUMNS = ["generation", "best", "mean", "median", "survivors", "heading_failures",
                   "blowups", "check_time", "best_completion", "best_mean_distance", "seconds"]


# ------------------------------------------------------- vector operators
def vector_variation(n: int, init_scale: float, rate: float, scale: float,
                     points: tuple[int, int]) -> ga.Variation[np.ndarray]:
    """GA operators on flat weight vectors (pure; every draw from the rng passed in)."""

    def random(rng: np.random.Generator) -> np.ndarray:
        return rng.normal(0.0, init_scale, n)

    def mutate(w: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        mask = rng.random(n) < rate
        return w + mask * rng.normal(0.0, scale, n)

    def crossover(a: np.ndarray, b: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        return n_point_crossover(a, b, rng, int(rng.integers(points[0], points[1] + 1)))

    def graft(a: np.ndarray, b: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        # splice one contiguous block of b into a at the same place
        i, j = sorted(int(x) for x in rng.integers(0, n + 1, 2))
        out = a.copy()
        out[i:j] = b[i:j]
        return out

    return ga.Variation(random=random, mutate=mutate, crossover=crossover, graft=graft,
                        copy=np.copy)


def n_point_crossover(a: np.ndarray, b: np.ndarray, rng: np.random.Generator,
                      k: int) -> np.ndarray:
    """Child alternating between a and b at k distinct cut points."""
    n = len(a)
    k = max(1, min(k, n - 1)) if n > 1 else 0
    cuts = np.sort(rng.choice(np.arange(1, n), size=k, replace=False)) if k else np.array([])
    take_b = np.zeros(n, dtype=bool)
    for c in cuts:
        take_b[int(c):] = ~take_b[int(c):]
    return np.where(take_b, b, a)


# ----------------------------------------------------------- check time
def next_check_time(current: float, survivors: int, population: int, period: float,
                    alpha: float) -> float:
    """eq. 14, never decreasing: t_c = ζ·[(1 − α)·S/M + α]."""
    return max(current, period * ((1.0 - alpha) * survivors / population + alpha))


# --------------------------------------------------------------- evaluation


def objective(ev: Evaluation, st) -> np.ndarray:
    """What the optimizer minimises (config `stage2.objective`): eq. 12-13's
    path fitness, or mean distance - completion_weight x completion with the
    blow-up penalty Q kept."""
    if st.objective == "paper":
        return ev.fitness
    blown = np.array([g == "blowup" for g in ev.groups], dtype=np.float64)
    return ev.mean_distance - st.completion_weight * ev.completion + st.penalty_blowup * blown


# ------------------------------------------------------------------ driver
def train(cfg: Config, genome: Genome, paths_spec: str, out: str, seed: int = 0,
          workers: int = 1, resume: bool = False, overwrite: bool = False,
          progress: bool = True, flight_path: FlightPath | None = None,
          ray: str | None = None, init: Brain | None = None) -> dict[str, Any]:
    """Run (or resume) stage 2 into run folder `out`; returns a summary.
    `init` (a brain of this creature and layout) is the start point instead of
    the zero vector: the GA's first individual and the centre of its random
    ones, or CMA-ES's initial mean (a curriculum: train on one path, go on
    with another)."""
    st = cfg.stage2
    if not resume and not paths_spec.startswith("random:"):
        generation_paths(paths_spec, cfg, seed, 0)  # refuse a bad path before touching `out`
    if not resume and init is not None:  # and a brain that does not fit
        _check_init(init, genome, Layout.for_genome(genome, st.hidden_ratio))
    if resume:
        run = RunDir.open(out, STAGE, lock=True)  # the folder is ours until run.unlock()
        state, warnings = run.read_checkpoint(STAGE)
        for w in warnings:
            print(f"patagia: warning: {w}; using the previous checkpoint")
        cfg = Config.from_dict(_read_toml(run.path / "config.toml"))
        st = cfg.stage2
        meta = _read_train_meta(run.path / "train.json")
        genome = Genome.from_dict(meta["genome"], cfg.genome)
        paths_spec, seed = meta["paths"], meta["seed"]
        if "path" in meta:  # the training path as it was when the run started
            flight_path = FlightPath(meta["path"]["name"], np.array(meta["path"]["waypoints"]))
    else:
        run = RunDir.create(out, STAGE, seed, overwrite=overwrite, lock=True)  # (locked, as above)
        write_atomic(run.path / "config.toml", cfg.dumps())
        meta = {"genome": genome.to_dict(), "paths": paths_spec, "seed": seed,
                "optimizer": st.optimizer}
        if init is not None:
            meta["init"] = [float(x) for x in init.weights]
        if not paths_spec.startswith("random:"):
            flight_path = flight_path or resolve(paths_spec, st.path_glide_ratio)
            meta["path"] = flight_path.to_dict()
        write_atomic(run.path / "train.json", json.dumps(meta, indent=1) + "\n")
        state = None

    evaluator = None
    if ray:  # Ray address: fly on the cluster, `workers` threads per task
        from ..sim.ray_backend import RayPathEvaluator

        evaluator = RayPathEvaluator(cfg, genome, ray, threads=workers)
    trainer = PathEvaluator(cfg, genome, workers, evaluator)
    layout = trainer.layout
    n = layout.n_weights
    w0 = np.array(meta.get("init", np.zeros(n)), dtype=np.float64)
    if w0.shape != (n,):
        raise RunDirError(f"{run.path / 'train.json'}: init has {w0.size} weights, "
                          f"expected {n}")
    period = st.steps * cfg.sim.control_dt
    variation = vector_variation(n, st.init_scale, st.mutation_rate, st.mutation_scale,
                                 st.crossover_points)
    breeding = ga.Breeding.from_config(cfg.ga)
    rng = np.random.default_rng(seed)
    es = None
    if state is None:
        generation = 0
        check_time = st.check_alpha * period
        history: list[dict[str, Any]] = []
        fitness_log: list[list[float]] = []
        if st.optimizer == "ga":
            # the zero vector reproduces the stage-1 gait exactly: a sound start
            # (or the --init brain, with the random ones spread around it)
            population = [w0.copy()] + [w0 + variation.random(rng)
                                        for _ in range(st.population - 1)]
        else:
            population = []
        best_w, best_f = w0.copy(), math.inf
        best_stale = False  # best_w was scored under an earlier, weaker check time
    else:
        generation = int(state["generation"])
        check_time = float(state["check_time"])
        history = list(state["history"])
        fitness_log = [list(f) for f in state.get("fitness_log", [])]
        rng.bit_generator.state = state["rng"]
        population = [np.array(w, dtype=np.float64) for w in state["population"]]
        best_w, best_f = np.array(state["best_weights"]), float(state["best_fitness"])
        best_stale = bool(state.get("best_stale", False))
    if st.optimizer == "cmaes":
        es = _cmaes(w0, st, seed)
        for f in fitness_log:  # replay: cma's sampling is seeded, so ask() repeats
            es.tell(es.ask(), f)

    bar = _Progress(st.generations, generation, enabled=progress)
    try:
        while generation < st.generations:
            t0 = time.time()
            if es is not None:
                population = [np.asarray(x, dtype=np.float64) for x in es.ask()]
            paths = [flight_path] if flight_path is not None else \
                generation_paths(paths_spec, cfg, seed, generation)
            ev, _ = trainer.evaluate(population, paths, check_time)
            score = objective(ev, st)
            survivors = ev.groups.count("survivor")
            i_best = int(np.argmin(score))
            gen_best_w = population[i_best].copy()
            if best_stale or score[i_best] <= best_f:
                best_w, best_f = gen_best_w, float(score[i_best])
            row = {"generation": generation, "best": float(score[i_best]),
                   "mean": float(np.mean(score)), "median": float(np.median(score)),
                   "survivors": survivors,
                   "heading_failures": ev.groups.count("heading_failure"),
                   "blowups": ev.groups.count("blowup"), "check_time": check_time,
                   "best_completion": float(ev.completion[i_best]),
                   "best_mean_distance": float(ev.mean_distance[i_best]),
                   "seconds": round(time.time() - t0, 3)}
            history.append(row)
            Brain(genome, layout, gen_best_w).save(run.generation_path(generation))
            if es is not None:
                es.tell([np.asarray(w) for w in population], list(score))
                fitness_log.append([float(f) for f in score])
                population = []
            else:
                off = ga.next_generation(population, list(-score), rng, variation, breeding)
                population = off.population
            new_check = next_check_time(check_time, survivors, len(ev.fitness), period,
                                        st.check_alpha)
            # a stricter check: a best found under the old one may fail it, so the
            # next generation's best takes over (the GA re-flies its elites anyway)
            best_stale = new_check > check_time
            check_time = new_check
            generation += 1
            run.write_history(HISTORY_COLUMNS, history)
            run.write_checkpoint(STAGE, {
                "generation": generation, "check_time": check_time, "history": history,
                "rng": rng.bit_generator.state,
                "population": [w.tolist() for w in population],
                "fitness_log": fitness_log, "best_weights": best_w.tolist(),
                "best_fitness": best_f, "best_stale": best_stale,
            })
            bar.update(generation, row, len(ev.fitness) * len(paths) / max(1e-9, time.time() - t0))
    finally:
        bar.close()
    Brain(genome, layout, best_w).save(run.path / "best.json")
    from ..sim.develop import export_mjcf

    write_atomic(run.path / "best.xml", export_mjcf(genome, cfg))
    run.unlock()  # the run folder's lock, taken above
    return {"best_fitness": best_f, "generations": generation, "history": history}


def _check_init(init: Brain, genome: Genome, layout) -> None:
    if init.genome.to_dict() != genome.to_dict():
        raise BrainError("--init: that brain was trained for another creature")
    if init.layout != layout:
        raise BrainError(f"--init: that brain has H={init.layout.n_hidden} hidden neurons, "
                         f"this run's stage2.hidden_ratio gives H={layout.n_hidden}")


def _cmaes(x0: np.ndarray, st, seed: int):
    n = x0.size
    try:
        import cma
    except ImportError:
        raise RunDirError("CMA-ES needs the cma package: pip install 'patagia[cmaes]'") from None
    opts = {"popsize": st.population, "seed": seed + 1, "verbose": -9, "verb_log": 0,
            "verb_disp": 0,
            # a full covariance of thousands of weights costs GBs and seconds per
            # generation; the diagonal (separable) variant scales linearly
            "CMA_diagonal": n > DIAGONAL_CMA_ABOVE}
    return cma.CMAEvolutionStrategy(x0, st.cmaes_sigma, opts)


def _read_toml(path: Path) -> dict:
    import tomllib

    try:
        return tomllib.loads(path.read_text())
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as e:
        raise RunDirError(f"{path} is unreadable: {e}") from None


def _read_train_meta(path: Path) -> dict:
    """train.json: the creature, the training paths and the seed of a stage-2 run."""
    try:
        meta = json.loads(path.read_text())
    except FileNotFoundError:
        raise RunDirError(f"{path.parent} is not a stage-2 run folder (no train.json)") from None
    except (OSError, UnicodeDecodeError, ValueError) as e:
        raise RunDirError(f"{path} is unreadable: {e}") from None
    if not isinstance(meta, dict) or not {"genome", "paths", "seed"} <= meta.keys():
        raise RunDirError(f"{path}: expected an object with genome, paths and seed")
    if not isinstance(meta["seed"], int) or not isinstance(meta["paths"], str):
        raise RunDirError(f"{path}: seed must be an integer and paths a string")
    return meta


class _Progress:
    def __init__(self, total: int, done: int, enabled: bool) -> None:
        self.enabled = enabled
        if not enabled:
            return
        from rich.progress import (
            BarColumn,
            MofNCompleteColumn,
            Progress,
            TextColumn,
            TimeRemainingColumn,
        )

        self.p = Progress(TextColumn("stage 2"), BarColumn(), MofNCompleteColumn(),
                          TextColumn("{task.fields[info]}"), TimeRemainingColumn())
        self.p.start()
        self.task = self.p.add_task("train", total=total, completed=done, info="")

    def update(self, done: int, row: dict, evals_per_s: float) -> None:
        if self.enabled:
            self.p.update(self.task, completed=done, info=(
                f"best {row['best']:.4g} mean {row['mean']:.4g} survivors {row['survivors']} "
                f"completion {row['best_completion']:.0%} t_c {row['check_time']:.1f}s "
                f"{evals_per_s:.1f} ep/s"))

    def close(self) -> None:
        if self.enabled:
            self.p.stop()


# --------------------------------------------------------------------- CLI
