"""Wall time of one stage-1 generation's evaluation: the local evaluator's
pipeline (the next part is developed while one flies) against developing and
flying part by part, on the same genomes, in one run.

    .venv/bin/python benchmarks/bench_generation.py [--population RUN] [--workers 2] [--repeats 3]

Without `--population`, 200 random genomes; with it, that stage-1 run's last
population under its config. Prints the seconds of each repeat, the ratio of the
medians, and the time developing takes alone.  See benchmarks/RESULTS.md."""

from __future__ import annotations

import argparse
import json
import statistics
import time

import numpy as np

from patagia.model.config import Config
from patagia.model.genome import random_genome
from patagia.sim.develop import develop
from patagia.sim.evaluate import LocalEvaluator
from patagia.stages.stage1 import evaluate_genomes, seed_population


class PartByPart:
    """The same evaluator without its pipeline (as the Ray backend is called)."""

    def __init__(self, inner: LocalEvaluator) -> None:
        self.inner = inner

    def evaluate(self, cfg, flights, **settings):
        return self.inner.evaluate(cfg, flights, **settings)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--population", metavar="RUN")
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--repeats", type=int, default=3)
    args = p.parse_args()
    if args.population:
        cfg = Config.load(f"{args.population}/config.toml")
        genomes = seed_population(args.population, cfg)
    else:
        cfg = Config()
        rng = np.random.default_rng(1)
        genomes = [random_genome(rng, cfg.genome) for _ in range(200)]
    piped = LocalEvaluator(workers=args.workers)
    plain = PartByPart(piped)
    chunk = max(8, 8 * args.workers)  # as evolve
    t = time.perf_counter()
    for g in genomes:
        develop(g, cfg)
    develop_s = time.perf_counter() - t
    times: dict[str, list[float]] = {"pipelined": [], "part_by_part": []}
    fitness = {}
    for _ in range(args.repeats):
        for name, ev in (("part_by_part", plain), ("pipelined", piped)):
            t = time.perf_counter()
            recs = evaluate_genomes(ev, genomes, None, cfg, chunk, lambda n: None)
            times[name].append(round(time.perf_counter() - t, 2))
            fitness[name] = [r["fitness"] for r in recs]
    assert fitness["pipelined"] == fitness["part_by_part"], "the pipeline changed a result"
    med = {k: statistics.median(v) for k, v in times.items()}
    print(json.dumps({
        "genomes": len(genomes), "workers": args.workers, "develop_alone_s": round(develop_s, 2),
        "develop_ms_each": round(develop_s / len(genomes) * 1e3, 2), **times,
        "part_by_part_over_pipelined": round(med["part_by_part"] / med["pipelined"], 3),
    }, indent=1))


if __name__ == "__main__":
    main()
