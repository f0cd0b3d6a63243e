"""Stage-2 results (issue 4): train a path-following network and fly the result.

Three studies, each a set of `patagia train` runs into OUT, then flights of the
best controller with `patagia simulate --brain ... --path ... --json`:

    # one run on a path, flown on it
    python experiments/stage2_results.py course --out /tmp/s2res --seed 1 \
        --optimizer cmaes --population 24 --generations 60 -- --set stage2.gyro=gravity

    # GA against CMA-ES at equal evaluations (population x generations), 3 seeds
    python experiments/stage2_results.py compare --out /tmp/s2res --seeds 1 2 3 \
        --population 24 --generations 20

    # trained on K fresh random paths per generation, flown on 5 held-out random
    # paths and on the course
    python experiments/stage2_results.py random --out /tmp/s2res --k 3 --seed 1 \
        --population 24 --generations 40

Arguments after `--` go to every `patagia train` (e.g. `--set` overrides).
Each study appends JSON lines to OUT/results.jsonl and prints a markdown table;
`compare` also draws OUT/compare.png: each generation's best fitness, and the
completion and mean distance of that best re-flown on the path, against
evaluations (`plot` redraws it from OUT/results.jsonl).
"""

from __future__ import annotations

import argparse
import csv
import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

HELD_OUT_SEED = 10_000  # random paths for testing: never a training generation's seed


def patagia(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "patagia.cli", *args], capture_output=True,
                          text=True, check=True)


def train(run: Path, creature: str, path_args: list[str], optimizer: str, seed: int,
          population: int, generations: int, steps: int, workers: int,
          extra: list[str]) -> float:
    t0 = time.time()
    # the paper's GA and CMA-ES over the whole network (Table 1 underneath: the
    # rows of RESULTS.md were trained before train had a preset)
    patagia("train", "--creature", creature, *path_args, "--optimizer", optimizer,
            "--preset", "paper",
            "--seed", str(seed), "--workers", str(workers), "--out", str(run), "--overwrite",
            "--quiet", "--set", f"stage2.population={population}",
            "--set", f"stage2.generations={generations}", "--set", f"stage2.steps={steps}",
            *extra)
    return time.time() - t0


def fly(creature: str, run: Path, path: str, steps: int) -> dict:
    from patagia.model.config import Config

    seconds = steps * Config.load(run / "config.toml").sim.control_dt
    out = patagia("simulate", creature, "--brain", str(run), "--path", path,
                  "--seconds", f"{seconds:g}", "--json", "--config", str(run / "config.toml"))
    return json.loads(out.stdout)


def history(run: Path) -> list[dict]:
    with open(run / "history.csv") as f:
        return list(csv.DictReader(f))


def record(out: Path, rec: dict) -> None:
    with open(out / "results.jsonl", "a") as f:
        f.write(json.dumps(rec) + "\n")


FLIGHT_KEYS = ("completion", "mean_path_distance", "max_path_distance", "heading_failure",
               "time_aloft", "end_reason")


def study_course(a: argparse.Namespace) -> list[dict]:
    run = a.out / f"{a.path}_{a.optimizer}_seed{a.seed}"
    wall = train(run, a.creature, ["--path", a.path], a.optimizer, a.seed, a.population,
                 a.generations, a.steps, a.workers, a.extra)
    flight = fly(a.creature, run, a.path, a.steps)
    rec = {"study": "course", "run": str(run), "path": a.path, "optimizer": a.optimizer,
           "seed": a.seed, "population": a.population, "generations": a.generations,
           "evaluations": a.population * a.generations, "wall_s": round(wall, 1),
           "extra": " ".join(a.extra), **{k: flight[k] for k in FLIGHT_KEYS}}
    record(a.out, rec)
    return [rec]


def study_compare(a: argparse.Namespace) -> list[dict]:
    recs = []
    for optimizer in ("ga", "cmaes"):
        for seed in a.seeds:
            run = a.out / f"compare_{optimizer}_seed{seed}"
            wall = train(run, a.creature, ["--path", a.path], optimizer, seed, a.population,
                         a.generations, a.steps, a.workers, a.extra)
            flight = fly(a.creature, run, a.path, a.steps)
            rows = history(run)
            curves = generation_curves(run, a.path, a.steps, a.workers)
            rec = {"study": "compare", "run": str(run), "path": a.path, "optimizer": optimizer,
                   "seed": seed, "population": a.population, "generations": a.generations,
                   "evaluations": a.population * a.generations, "wall_s": round(wall, 1),
                   "extra": " ".join(a.extra),
                   "curve_best": [float(r["best"]) for r in rows],
                   "curve_completion": curves["completion"],
                   "curve_distance": curves["mean_path_distance"],
                   "curve_survivors": [int(r["survivors"]) for r in rows],
                   **{k: flight[k] for k in FLIGHT_KEYS}}
            record(a.out, rec)
            recs.append(rec)
    compare_figure(recs, a.population, a.out / "compare.png")
    return recs


def generation_curves(run: Path, path: str, steps: int, workers: int) -> dict[str, list]:
    """Each generation's best re-flown on the path for the whole flight (heading
    checked all along, as `simulate` flies it): completion and mean distance."""
    from patagia.model.brain import Brain
    from patagia.model.config import Config
    from patagia.model.paths import resolve
    from patagia.sim.develop import develop
    from patagia.sim.episode import core_brain, core_path, episode_settings
    from patagia.sim.episode import fly as fly_batch

    cfg = Config.load(run / "config.toml")
    brains = [Brain.load(f) for f in sorted((run / "generations").glob("gen_*.json"))]
    creature = develop(brains[0].genome, cfg)
    s = episode_settings(cfg, steps=steps)
    s.check_time, s.abort_on_heading_failure = steps * cfg.sim.control_dt, False
    flight_path = core_path(resolve(path, cfg.stage2.path_glide_ratio), cfg)
    res = fly_batch([creature] * len(brains), s, workers,
                    [core_brain(b.layout, b.weights) for b in brains], [flight_path] * len(brains))
    return {"completion": [r.completion for r in res],
            "mean_path_distance": [r.mean_path_distance for r in res]}


def compare_figure(recs: list[dict], population: int, out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(15, 4.2))
    colors = {"ga": "tab:blue", "cmaes": "tab:red"}
    for rec in recs:
        evals = population * (np.arange(len(rec["curve_best"])) + 1)
        # each generation's best as scored then: not comparable across a rise of
        # the check time (eq. 14), so no running minimum
        best = np.asarray(rec["curve_best"])
        label = f"{rec['optimizer']} seed {rec['seed']}"
        kw = {"color": colors[rec["optimizer"]], "alpha": 0.8, "label": label}
        axes[0].plot(evals, best, **kw)
        axes[1].plot(evals, rec["curve_completion"], **kw)
        axes[2].plot(evals, rec["curve_distance"], **kw)
    if max(np.max(np.abs(r["curve_best"])) for r in recs) >= 1e4:  # group penalties P, Q
        axes[0].set_yscale("symlog", linthresh=1e4)
    axes[1].set_ylim(-0.02, 1.02)
    axes[0].set_ylabel("generation's best fitness (eq. 12-13, lower is better)")
    axes[1].set_ylabel("completion of the generation's best (re-flown)")
    axes[2].set_ylabel("mean distance of the generation's best (m)")
    axes[2].set_yscale("log")
    for ax in axes:
        ax.set_xlabel("evaluations")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    fig.suptitle(f"GA against CMA-ES on '{recs[0]['path']}' at equal evaluations")
    fig.tight_layout()
    fig.savefig(out, dpi=110)


def study_plot(a: argparse.Namespace) -> list[dict]:
    """Redraw OUT/compare.png from the compare records in OUT/results.jsonl."""
    recs = [json.loads(line) for line in (a.out / "results.jsonl").read_text().splitlines()]
    recs = [r for r in recs if r["study"] == "compare"]
    compare_figure(recs, recs[0]["population"], a.out / "compare.png")
    return recs


def held_out_paths(out: Path, count: int, difficulty: float, glide_ratio: float) -> list[str]:
    from patagia.model.paths import random_path

    files = []
    for i in range(count):
        p = random_path(np.random.default_rng([HELD_OUT_SEED, i]), difficulty,
                        glide_ratio=glide_ratio)
        f = out / f"held_out_{i}.json"
        p.save(f)
        files.append(str(f))
    return files


def study_random(a: argparse.Namespace) -> list[dict]:
    from patagia.model.config import Config

    run = a.out / f"random{a.k}_{a.optimizer}_seed{a.seed}"
    wall = train(run, a.creature, ["--paths", f"random:{a.k}"], a.optimizer, a.seed,
                 a.population, a.generations, a.steps, a.workers, a.extra)
    cfg = Config.load(run / "config.toml")
    files = held_out_paths(a.out, 5, cfg.stage2.random_difficulty, cfg.stage2.path_glide_ratio)
    recs = []
    for name in [*files, "course"]:
        flight = fly(a.creature, run, name, a.steps)
        rec = {"study": "random", "run": str(run), "k": a.k, "optimizer": a.optimizer,
               "seed": a.seed, "population": a.population, "generations": a.generations,
               "wall_s": round(wall, 1), "extra": " ".join(a.extra),
               "flown_on": Path(name).stem, **{k: flight[k] for k in FLIGHT_KEYS}}
        record(a.out, rec)
        recs.append(rec)
    return recs


def table(recs: list[dict]) -> str:
    lines = ["| study | optimizer | seed | pop × gen | wall (s) | flown on | completion | "
             "mean distance (m) | max distance (m) | heading failure |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for r in recs:
        lines.append(
            f"| {r['study']} | {r['optimizer']} | {r['seed']} | "
            f"{r['population']} × {r['generations']} | {r['wall_s']} | "
            f"{r.get('flown_on', r.get('path'))} | {r['completion']:.3f} | "
            f"{r['mean_path_distance']:.1f} | {r['max_path_distance']:.1f} | "
            f"{r['heading_failure']} |")
    return "\n".join(lines)


def main() -> None:
    argv = sys.argv[1:]
    extra: list[str] = []
    if "--" in argv:
        i = argv.index("--")
        argv, extra = argv[:i], argv[i + 1:]
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("study", choices=["course", "compare", "random", "plot"])
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--creature", default="examples/glider.json")
    ap.add_argument("--path", default="course")
    ap.add_argument("--optimizer", default="cmaes", choices=["ga", "cmaes"])
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3])
    ap.add_argument("--k", type=int, default=3)
    ap.add_argument("--population", type=int, default=24)
    ap.add_argument("--generations", type=int, default=20)
    ap.add_argument("--steps", type=int, default=2600)
    ap.add_argument("--workers", type=int, default=2)
    a = ap.parse_args(argv)
    a.extra = extra
    a.out.mkdir(parents=True, exist_ok=True)
    recs = {"course": study_course, "compare": study_compare, "random": study_random,
            "plot": study_plot}[a.study](a)
    print(table(recs))


if __name__ == "__main__":
    main()
