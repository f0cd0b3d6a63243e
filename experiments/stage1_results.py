"""Stage-1 results table: evolve several seeds with the paper's fitness (eq. 11)
and with the energy-holding option, then fly each final best for 100 s.

    python experiments/stage1_results.py --out /tmp/s1res --seeds 1 2 3 \
        --population 200 --generations 100 --steps 500

Writes one JSON line per run to OUT/results.jsonl and prints a markdown table.
A run folder left part-way (the job was stopped or killed) is resumed,
not restarted; its wall time is the sum of its generations' seconds.
"""

from __future__ import annotations

import argparse
import csv
import json
import subprocess
import sys
import time
from pathlib import Path

VARIANTS = {
    "eq11": [],
    # DESIGN §2.5: energy height held, flights of 30 s, soft power/attitude penalties
    "energy": ["--set", "stage1.energy=true", "--set", "stage1.energy_weight=5",
               "--set", "fitness.steps=600"],
}


def patagia(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "patagia.cli", *args], capture_output=True,
                          text=True, check=True)


def run_one(out: Path, variant: str, seed: int, population: int, generations: int,
            steps: int, workers: int) -> dict:
    run = out / f"{variant}_seed{seed}"
    t0 = time.time()
    if (run / "checkpoint.json").exists():  # a run stopped part-way: go on from there
        patagia("evolve", "--out", str(run), "--workers", str(workers), "--resume")
    else:
        # Table 1 underneath (the rows of RESULTS.md were bred before evolve had a preset)
        patagia("evolve", "--out", str(run), "--seed", str(seed), "--workers", str(workers),
                "--overwrite", "--preset", "paper", "--set", f"ga.population={population}",
                "--set", f"ga.generations={generations}", "--set", f"fitness.steps={steps}",
                *VARIANTS[variant])
    with open(run / "history.csv") as f:
        rows = list(csv.DictReader(f))
    # the generations' own seconds add up across resumes
    wall = sum(float(r["seconds"]) for r in rows) if rows else time.time() - t0
    first_aloft = next((int(r["generation"]) for r in rows if int(r["aloft"]) > 0), None)
    flight = json.loads(patagia("simulate", str(run), "--seconds", "100", "--json").stdout)
    rec = {"variant": variant, "seed": seed, "population": population,
           "generations": generations, "wall_s": round(wall, 1), "first_aloft_gen": first_aloft,
           "best_fitness": float(rows[-1]["best"]), **{k: flight[k] for k in (
               "time_aloft", "end_reason", "mean_speed", "mean_sink_rate",
               "mean_power_per_kg", "distance_forward")}}
    with open(out / "results.jsonl", "a") as f:
        f.write(json.dumps(rec) + "\n")
    return rec


def table(out: Path) -> str:
    lines = ["| variant | seed | pop × gen | wall (s) | first aloft gen | 100 s: aloft (s) | "
             "end | forward speed (m/s) | sink rate (m/s) | servo W/kg |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    runs = {}  # a run flown again (resumed after it ended) keeps its last line
    for line in (out / "results.jsonl").read_text().splitlines():
        r = json.loads(line)
        runs[r["variant"], r["seed"], r["population"], r["generations"]] = r
    for _, r in sorted(runs.items()):
        lines.append(f"| {r['variant']} | {r['seed']} | {r['population']} × {r['generations']} | "
                     f"{r['wall_s']:.0f} | {r['first_aloft_gen']} | {r['time_aloft']:.1f} | "
                     f"{r['end_reason']} | {r['mean_speed']:.1f} | {r['mean_sink_rate']:.1f} | "
                     f"{r['mean_power_per_kg']:.1f} |")
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3, 4, 5])
    ap.add_argument("--variants", nargs="+", default=list(VARIANTS))
    ap.add_argument("--population", type=int, default=200)
    ap.add_argument("--generations", type=int, default=100)
    ap.add_argument("--steps", type=int, default=500)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--table-only", action="store_true")
    a = ap.parse_args()
    a.out.mkdir(parents=True, exist_ok=True)
    if not a.table_only:
        for seed in a.seeds:
            for v in a.variants:
                r = run_one(a.out, v, seed, a.population, a.generations, a.steps, a.workers)
                print(json.dumps(r), flush=True)
    print(table(a.out))


if __name__ == "__main__":
    main()
