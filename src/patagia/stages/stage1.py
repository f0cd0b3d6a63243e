"""Stage 1 (paper: Evolution Process, Results; DESIGN.md §2.5): evolve body and
gait with the paper's GA. Fitness is eq. 11 from the C++ episode (plus the
optional energy-holding term of config `[stage1]`); at a quarter of the period
a flight is culled when its fitness is below ⅕ of the previous generation's
least fitness (only when that is positive). Every finished generation is
checkpointed, so `patagia evolve --resume` continues a killed run exactly."""

from __future__ import annotations

import json
import math
import statistics
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np

from ..model import operators
from ..model.config import Config, ConfigError
from ..model.genome import Genome, GenomeError, random_genome
from ..runs import RunDir, RunDirError, check_rng_state, write_atomic, write_trim
from ..search.ga import Breeding, Variation, n_elites, next_generation
from ..sim.develop import develop
from ..sim.evaluate import Evaluator, Flight, LocalEvaluator
from ..sim.flight import FlightError
from ..sim.metrics import FLAP_JOINTS, flown_strouhal, root_stroke
from ..sim.trim import measure_trim
from .progress import Progress

STAGE = "stage1"
HISTORY_COLUMNS = ["generation", "best", "mean", "median", "aloft", "culled", "blowups",
                   "seconds"]
# metrics kept per individual in the checkpoint (from episode.Result)
METRICS = ("time_aloft", "end_reason", "distance_forward", "mean_speed", "mean_sink_rate",
           "mean_power_per_kg", "steps")
# keys `--set` may change on --resume (everything else would change the run)
RESUMABLE_KEYS = ("ga.generations",)


# ------------------------------------------------------------------ variation
def variation(cfg: Config) -> Variation[Genome]:
    """The genome operators with this config's ranges and rates."""
    r, ga = cfg.genome, cfg.ga
    return Variation(
        random=partial(operators.random_individual, r=r),
        mutate=partial(operators.mutate, r=r, rate=ga.mutation_rate, scale=ga.mutation_scale),
        crossover=partial(operators.crossover, r=r, points=ga.crossover_points),
        graft=partial(operators.graft, r=r),
    )


# -------------------------------------------------------------------- fitness
def needs_recording(cfg: Config) -> bool:
    return cfg.stage1.energy


def energy_term(recording: dict[str, np.ndarray] | None, result: Any, cfg: Config,
                strouhal: float = 0.0) -> float:
    """Optional term (DESIGN.md §2.5): energy height z + v²/2g gained from the
    settling time to the end (a glider loses its sink rate × time, level flight
    nothing; a flight that reaches the ground loses all of it), minus a soft
    penalty on servo power above the budget, on roll or pitch beyond the
    attitude limit and, with `min_stroke`, on a wing-root stroke short of it
    and, with `min_strouhal`, on a Strouhal number `strouhal` (the flight's from
    `settle` on, `flown_strouhal`) short of it.
    A flight that ends before settling is scored from its start. A blow-up
    (`recording` None: no flight to score) loses all the energy height it
    started with, and nothing else counts: its last sound rows, speeding up
    towards the blow-up, would look like energy gained, and a flight MuJoCo
    stopped with an error would be scored 0, far above the creatures that fall."""
    s, g = cfg.stage1, cfg.sim.gravity
    all_lost = -(cfg.sim.altitude + cfg.sim.speed ** 2 / (2.0 * g))
    if recording is None:
        return s.energy_weight * all_lost
    t, qpos, qvel = recording["time"], recording["qpos"], recording["qvel"]
    height = qpos[:, 2] + (qvel[:, :3] ** 2).sum(axis=1) / (2.0 * g)
    start = settle_row(t, cfg)
    gained = float(height[-1] - height[start])
    if not math.isfinite(gained):  # a blow-up that went unnoticed
        gained = all_lost
    elif result.end_reason == "ground":
        # reaching the ground loses all the energy height left: otherwise a fast
        # dive, which turns height into speed until it hits, would look cheap
        gained = -float(height[start])
    term = s.energy_weight * gained
    term -= s.power_weight * max(0.0, result.mean_power_per_kg - s.power_budget) * \
        result.time_aloft
    w, x, y, z = (qpos[:, k] for k in range(3, 7))
    # math's atan2 and asin, not numpy's: numpy picks its loops for the CPU
    # (SVML on AVX-512), so a fitness would round differently on another machine
    roll = np.array([math.atan2(u, v) for u, v in zip((2 * (w * x + y * z)).tolist(),
                                                     (1 - 2 * (x * x + y * y)).tolist(),
                                                     strict=True)])
    pitch = np.array([math.asin(u) for u in np.clip(2 * (w * y - z * x), -1.0, 1.0).tolist()])
    excess = np.maximum(0.0, np.abs(roll) - s.attitude_limit) + \
        np.maximum(0.0, np.abs(pitch) - s.attitude_limit)
    excess = np.nan_to_num(excess[1:], nan=math.pi)
    term -= s.attitude_weight * float(excess.sum()) * cfg.sim.control_dt
    if s.min_stroke > 0:
        term -= s.stroke_weight * max(0.0, s.min_stroke - root_stroke(qpos[start:], FLAP_JOINTS))
    if s.min_strouhal > 0:
        term -= s.strouhal_weight * max(0.0, s.min_strouhal - strouhal)
    return term


def settle_row(t: np.ndarray, cfg: Config) -> int:
    """The first recorded row at or after `stage1.settle` (0 for a flight that ends before)."""
    return int(np.searchsorted(t, cfg.stage1.settle - 1e-9)) if t[-1] >= cfg.stage1.settle \
        else 0


def stage1_strouhal(genome: Genome, recording: dict[str, np.ndarray] | None,
                    cfg: Config) -> float:
    """The Strouhal number `min_strouhal` judges: `flown_strouhal` over the
    recorded rows from `settle` on, of the genome developed again (0 for a
    blow-up, which has no flight to judge)."""
    if recording is None:
        return 0.0
    start = settle_row(recording["time"], cfg)
    return flown_strouhal(develop(genome, cfg), recording["qpos"][start:],
                          recording["qvel"][start:])


def score(result: Any, cfg: Config, genome: Genome | None = None) -> dict[str, Any]:
    """The per-individual record kept in checkpoints: fitness (what the GA
    ranks), eq11 (the C++ episode's eq. 11 value, used for the cull) and metrics.
    `genome` (the flight's) is needed with `stage1.min_strouhal` only."""
    eq11 = float(result.fitness)
    end = result.end_reason
    if not math.isfinite(eq11):
        eq11, end = 0.0, "blowup"
    fitness = eq11
    if needs_recording(cfg):
        # a flight MuJoCo stopped with an error is a blow-up too (its end_reason)
        recording = result.recording if end != "blowup" else None
        strouhal = 0.0
        if cfg.stage1.min_strouhal > 0:
            if genome is None:
                raise ValueError("stage1.min_strouhal scores the flight's genome: pass it")
            strouhal = stage1_strouhal(genome, recording, cfg)
        fitness = eq11 + energy_term(recording, result, cfg, strouhal)
    rec = {"fitness": fitness, "eq11": eq11}
    for k in METRICS:
        v = getattr(result, k)
        rec[k] = v if isinstance(v, str | int) else (float(v) if math.isfinite(v) else 0.0)
    rec["end_reason"] = end
    return rec


def cull_threshold(prev_least: float | None, cfg: Config) -> float | None:
    """⅕ (fitness.cull_ratio) of the previous generation's least fitness, when positive."""
    if prev_least is None or not prev_least > 0:
        return None
    return cfg.fitness.cull_ratio * prev_least


# ---------------------------------------------------------------- run state
@dataclass
class Generation:
    """One evaluated generation."""

    number: int
    population: list[Genome]
    records: list[dict[str, Any]]

    @property
    def fitness(self) -> list[float]:
        return [r["fitness"] for r in self.records]

    @property
    def best_index(self) -> int:
        f = self.fitness
        return max(range(len(f)), key=lambda k: (f[k], -k))

    @property
    def least_eq11(self) -> float:
        return min(r["eq11"] for r in self.records)


@dataclass
class Evolution:
    """What `evolve` returns."""

    run: RunDir
    best: Genome
    best_record: dict[str, Any]
    history: list[dict[str, Any]] = field(default_factory=list)
    evaluations: int = 0


def history_row(gen: Generation, seconds: float) -> dict[str, Any]:
    f = gen.fitness
    ends = [r["end_reason"] for r in gen.records]
    return {"generation": gen.number, "best": max(f), "mean": statistics.fmean(f),
            "median": statistics.median(f), "aloft": ends.count("timeout"),
            "culled": ends.count("culled"), "blowups": ends.count("blowup"),
            "seconds": round(seconds, 3)}


def _summary(row: dict[str, Any], population: int) -> str:
    """A finished generation as the progress output shows it."""
    return (f"best {row['best']:.1f} mean {row['mean']:.1f} median {row['median']:.1f} "
            f"aloft {row['aloft']}/{population} culled {row['culled']} "
            f"blowups {row['blowups']}")


def _checkpoint_state(gen: Generation, rng: np.random.Generator, history: list[dict],
                      evaluations: int) -> dict[str, Any]:
    return {
        "generation": gen.number,
        "population": [g.to_dict() for g in gen.population],
        "records": gen.records,
        "fitness": gen.fitness,
        "prev_least": gen.least_eq11,  # the next generation's cull reference
        "rng": rng.bit_generator.state,
        "history": history,
        "evaluations": evaluations,
    }


def _restore(doc: dict[str, Any], cfg: Config, path: Path) -> tuple[Generation, dict, list, int]:
    try:
        population = [Genome.from_dict(g, cfg.genome) for g in doc["population"]]
        records = [dict(r) for r in doc["records"]]
        number = doc["generation"]
        rng_state = check_rng_state(doc["rng"], path)
        history = [dict(h) for h in doc["history"]]
        evaluations = doc.get("evaluations", 0)
    except (KeyError, TypeError, ValueError, GenomeError) as e:
        raise RunDirError(f"checkpoint in {path} does not match this config: {e}") from None
    if not (_is_count(number) and _is_count(evaluations)):
        raise RunDirError(f"checkpoint in {path}: generation and evaluations must be "
                          "integers >= 0")
    if not population or len(records) != len(population) or len(history) != number + 1:
        raise RunDirError(f"checkpoint in {path} is inconsistent (population, records and "
                          "history lengths disagree)")
    for r in records:
        _check_record(r, path)
    if doc.get("fitness", [r["fitness"] for r in records]) != [r["fitness"] for r in records]:
        raise RunDirError(f"checkpoint in {path} is inconsistent (fitness and records "
                          "disagree)")
    for h in history:
        if not set(HISTORY_COLUMNS) <= h.keys():
            raise RunDirError(f"checkpoint in {path}: a history row lacks one of "
                              f"{', '.join(HISTORY_COLUMNS)}")
    return Generation(number, population, records), rng_state, history, evaluations


def _is_count(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool) and v >= 0


def _check_record(r: dict[str, Any], path: Path) -> None:
    """One individual's checkpoint record (`score`): its numbers finite, end_reason a string."""
    for k in ("fitness", "eq11", *METRICS):
        v = r.get(k)
        ok = isinstance(v, str) if k == "end_reason" else \
            isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)
        if not ok:
            raise RunDirError(f"checkpoint in {path}: a record's {k} is {v!r}")


# -------------------------------------------------------------------- driver
def evaluate_genomes(evaluator: Evaluator, genomes: list[Genome], threshold: float | None,
                     cfg: Config, chunk: int,
                     report: Callable[[int], None]) -> list[dict[str, Any]]:
    """The checkpoint record (`score`) of each genome, flown `chunk` at a time
    (recorded when the fitness needs it); `report(n)` after each chunk."""
    flights = [Flight(g) for g in genomes]
    parts = [flights[k:k + chunk] for k in range(0, len(flights), chunk)]
    how = {"cull_threshold": threshold, "record": needs_recording(cfg)}
    pipelined = getattr(evaluator, "evaluate_parts", None)  # LocalEvaluator's
    flown = pipelined(cfg, parts, **how) if pipelined else \
        (evaluator.evaluate(cfg, part, **how) for part in parts)
    records: list[dict[str, Any]] = []
    for part, results in zip(parts, flown, strict=True):
        records += [score(r, cfg, f.genome) for f, r in zip(part, results, strict=True)]
        report(len(part))
    return records


def _finish(run: RunDir, gen: Generation, cfg: Config) -> tuple[Genome, dict[str, Any]]:
    from ..sim.develop import export_mjcf

    best = gen.population[gen.best_index]
    write_atomic(run.path / "best.xml", export_mjcf(best, cfg))
    write_atomic(run.path / "best.json", best.to_json() + "\n")
    try:
        write_trim(run.path, measure_trim(best, cfg))
    except FlightError as e:  # the best cannot be flown again: no trim to record
        print(f"patagia: warning: no trim recorded for the best creature: {e}", file=sys.stderr)
    return best, gen.records[gen.best_index]


def seed_population(source: str | Path, cfg: Config) -> list[Genome]:
    """The genomes `patagia evolve --init` starts generation 0 from: a stage-1 run
    folder's last finished population, fittest first; a genome file; or a JSON
    list of genomes (a run folder's `init.json`)."""
    p = Path(source)
    if p.is_dir():
        doc, _ = RunDir.open(p, STAGE).read_checkpoint(STAGE)
        gen = _restore(doc, cfg, p)[0]
        fitness = gen.fitness
        order = sorted(range(len(fitness)), key=lambda k: -fitness[k])
        return [gen.population[k] for k in order]
    try:
        data = json.loads(p.read_text())
    except OSError as e:
        raise RunDirError(f"--init {source}: no such run folder or genome file "
                          f"({e.strerror or e})") from None
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        raise RunDirError(f"--init {source}: not a genome file: {e}") from None
    try:
        return [Genome.from_dict(g, cfg.genome) for g in (data if isinstance(data, list)
                                                          else [data])]
    except GenomeError as e:
        raise RunDirError(f"--init {source}: {e}") from None


def evolve(cfg: Config, out: str | Path, seed: int = 0, workers: int = 1,
           resume: bool = False, overwrite: bool = False, evaluator: Evaluator | None = None,
           progress: bool = False, init: list[Genome] | None = None) -> Evolution:
    """Run (or resume) stage 1 into the run folder `out`.

    `cfg.ga.generations` generations are evaluated, generation 0 being random, or
    `init` (`seed_population`) then random genomes up to the population size:
    flown again under `cfg`, so a population evolved under one fitness goes on
    under another. The run folder keeps them in `init.json`.
    On resume the folder's config.toml is authoritative except for the keys in
    RESUMABLE_KEYS, which the caller may have changed in `cfg`."""
    out = Path(out)
    total = cfg.ga.generations
    if total < 1:
        raise ConfigError(f"ga.generations = {total}: evolve needs at least 1")
    if cfg.ga.population < 2:
        raise ConfigError(f"ga.population = {cfg.ga.population}: expected at least 2")
    size = cfg.ga.population
    rng = np.random.default_rng(seed)
    state: Generation | None = None
    history: list[dict[str, Any]] = []
    evaluations = 0
    if resume:
        run = RunDir.open(out, STAGE, lock=True)  # the folder is ours until run.unlock()
        doc, warnings = run.resume_checkpoint(STAGE)
        for w in warnings:
            print(f"patagia: warning: {w}; resuming from generation {doc['generation']} "
                  "(checkpoint.prev.json)", file=sys.stderr)
        if doc is None:  # killed during generation 0: start it again, as it started
            init = seed_population(out / "init.json", cfg) if (out / "init.json").exists() \
                else []
        else:
            state, rng_state, history, evaluations = _restore(doc, cfg, out)
            rng.bit_generator.state = rng_state
        if state is not None and state.number >= total:
            raise ConfigError(f"ga.generations = {total}: the run in {out} already has "
                              f"{state.number + 1} generations")
        if state is None or state.number < total - 1:  # the old result no longer stands
            (out / "best.json").unlink(missing_ok=True)
            (out / "best.xml").unlink(missing_ok=True)
    else:
        run = RunDir.create(out, STAGE, seed, overwrite=overwrite, lock=True)  # (locked, as above)
        init = (init or [])[:size]
        if init:
            write_atomic(out / "init.json", json.dumps([g.to_dict() for g in init]) + "\n")
    write_atomic(out / "config.toml", cfg.dumps())

    evaluator = evaluator or LocalEvaluator(workers)
    # an evaluator may say how many flights keep it busy (RayEvaluator.batch)
    chunk = getattr(evaluator, "batch", None) or max(8, 8 * workers)
    elites = n_elites(size, cfg.ga.elite)
    planned = size + (total - 1) * (size - elites)
    breeding, ops = Breeding.from_config(cfg.ga), variation(cfg)

    def commit(gen: Generation, seconds: float) -> None:
        row = history_row(gen, seconds)
        history.append(row)
        best = gen.population[gen.best_index]
        write_atomic(run.generation_path(gen.number), best.to_json() + "\n")
        run.write_history(HISTORY_COLUMNS, history)
        run.write_checkpoint(STAGE, _checkpoint_state(gen, rng, history, evaluations))
        bar.generation_done(gen.number, _summary(row, len(gen.population)), seconds)

    done = 0 if state is None else size + state.number * (size - elites)
    with Progress("stage 1", total, planned, enabled=progress, done=done) as bar:
        if state is None:
            t0 = time.perf_counter()
            population = init + [random_genome(rng, cfg.genome)
                                 for _ in range(size - len(init))]
            records = evaluate_genomes(evaluator, population, None, cfg, chunk,
                                lambda n: bar.advance(n, 0))
            evaluations += len(population)
            state = Generation(0, population, records)
            commit(state, time.perf_counter() - t0)
        while state.number < total - 1:
            t0 = time.perf_counter()
            number = state.number + 1
            off = next_generation(state.population, state.fitness, rng, ops, breeding, size)
            n_el = off.kinds.count("elite")
            # elites are unchanged and flights deterministic: they keep their records
            kept = [dict(state.records[p[0]]) for p in off.parents[:n_el]]
            threshold = cull_threshold(state.least_eq11, cfg)
            fresh = evaluate_genomes(evaluator, off.population[n_el:], threshold, cfg, chunk,
                              lambda n, g=number: bar.advance(n, g))
            evaluations += len(fresh)
            state = Generation(number, off.population, kept + fresh)
            commit(state, time.perf_counter() - t0)
    best, record = _finish(run, state, cfg)
    run.unlock()  # the run folder's lock, taken above
    return Evolution(run=run, best=best, best_record=record, history=history,
                     evaluations=evaluations)


# ------------------------------------------------------------------------ CLI
