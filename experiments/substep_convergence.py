"""Is the physics substep converged?  The same genomes flown at several
`sim.substep` values, against the finest (issue 3: the time of a stage-1 run is
bound by the substep).

    .venv/bin/python experiments/substep_convergence.py \
        --bests RUN [RUN ...] --populations RUN [RUN ...] [--random 200]

- `--bests`: each stage-1 run's final best, flown `--seconds` (100) under its
  run's config: end, time aloft, mean speed, mean sink rate per substep.
- `--populations`: each run's last population (and `--random` random genomes
  under the default config), flown one evaluation period as the GA flies them
  (its stage-1 fitness, the energy term included). Per substep: the ends, the
  median |fitness change| against the finest substep, and how many of the top
  20% (the elites) stay the top 20%.  The row `+1e-9 m/s` is the chaos floor:
  the default substep with the start speed changed by 1e-9 m/s, so a change of
  the same size as it is no discretisation error.
See benchmarks/RESULTS.md."""

from __future__ import annotations

import argparse
import copy
import json
import time

import numpy as np

from patagia.model.config import Config
from patagia.model.genome import Genome, random_genome
from patagia.sim.evaluate import Flight, LocalEvaluator
from patagia.stages.stage1 import evaluate_genomes, seed_population

SUBSTEPS = (0.0025, 0.005, 0.01, 0.0125, 0.025)


def at(cfg: Config, substep: float | None = None, speed_change: float = 0.0) -> Config:
    c = copy.deepcopy(cfg)
    if substep is not None:
        c.sim.substep = substep
    c.sim.speed += speed_change
    return c


def bests(runs: list[str], substeps: list[float], seconds: float, workers: int) -> list[dict]:
    rows = []
    for run in runs:
        cfg = Config.load(f"{run}/config.toml")
        genome = Genome.load(f"{run}/best.json", cfg.genome)
        for h in substeps:
            c = at(cfg, h)
            steps = round(seconds / c.sim.control_dt)
            r = LocalEvaluator(workers).evaluate(c, [Flight(genome)], steps=steps)[0]
            rows.append({"run": run, "substep": h, "end": r.end_reason,
                         "time_aloft": round(r.time_aloft, 1),
                         "mean_speed": round(r.mean_speed, 2),
                         "mean_sink_rate": round(r.mean_sink_rate, 2)})
            print(json.dumps(rows[-1]), flush=True)
    return rows


def ga_fitness(genomes: list[Genome], cfg: Config, workers: int) -> tuple[np.ndarray, list[str]]:
    """Stage-1 fitness and end of each genome, scored as evolve scores them."""
    ev = LocalEvaluator(workers)
    recs = evaluate_genomes(ev, genomes, None, cfg, max(8, 8 * workers), lambda n: None)
    return np.array([r["fitness"] for r in recs]), [r["end_reason"] for r in recs]


def populations(sets: list[tuple[str, Config, list[Genome]]], substeps: list[float],
                default: float, workers: int) -> list[dict]:
    rows = []
    for label, cfg, genomes in sets:
        ref, _ = ga_fitness(genomes, at(cfg, substeps[0]), workers)
        elites = max(1, round(cfg.ga.elite * len(genomes)))
        cases = [(f"{h:g}", at(cfg, h)) for h in substeps]
        cases.append((f"{default:g} +1e-9 m/s", at(cfg, default, 1e-9)))
        base = None
        for name, c in cases:
            t = time.perf_counter()
            f, ends = ga_fitness(genomes, c, workers)
            against = base if name.endswith("m/s") else ref
            top_against = set(np.argsort(-against)[:elites])
            rows.append({
                "set": label, "substep": name, "seconds": round(time.perf_counter() - t, 1),
                "timeout": ends.count("timeout"), "ground": ends.count("ground"),
                "blowup": ends.count("blowup"),
                "median_abs_change": round(float(np.median(np.abs(f - against))), 2),
                "median_abs_fitness": round(float(np.median(np.abs(against))), 1),
                "elites_kept": f"{len(top_against & set(np.argsort(-f)[:elites]))}/{elites}",
                "against": "the same substep" if name.endswith("m/s") else f"{substeps[0]:g}",
            })
            if name == f"{default:g}":
                base = f
            print(json.dumps(rows[-1]), flush=True)
    return rows


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--bests", nargs="*", default=[], metavar="RUN")
    p.add_argument("--populations", nargs="*", default=[], metavar="RUN")
    p.add_argument("--random", type=int, default=200, help="random genomes (0: none)")
    p.add_argument("--substeps", type=float, nargs="+", default=list(SUBSTEPS))
    p.add_argument("--seconds", type=float, default=100.0, help="flight of each best")
    p.add_argument("--workers", type=int, default=2)
    args = p.parse_args()
    substeps = sorted(args.substeps)
    default = Config().sim.substep
    if default not in substeps:
        p.error(f"--substeps must include the default substep {default:g}")
    bests(args.bests, substeps, args.seconds, args.workers)
    sets = []
    if args.random:
        cfg = Config()
        sets.append((f"{args.random} random", cfg,
                     [random_genome(np.random.default_rng(1000 + i), cfg.genome)
                      for i in range(args.random)]))
    for run in args.populations:
        cfg = Config.load(f"{run}/config.toml")
        sets.append((run, cfg, seed_population(run, cfg)))
    populations(sets, substeps, default, args.workers)


if __name__ == "__main__":
    main()
