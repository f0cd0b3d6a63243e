"""Search a body's flapping gait in free flight: how little can it sink?

CMA-ES (`patagia.search.cmaes`) searches, for the creature's first four wing
segments, each θ controller (and with `--points 2` each ψ controller) and the
cycle and tail bend, keeping the body; the other joints are held still. The
cost is the steady sink rate (`simulate`'s `steady_sink_rate`, from 20 s of a
`--seconds` flight) plus penalties for servo power above `--budget` W/kg, a
Strouhal number below `--min-strouhal` and a root stroke below `--min-stroke`
degrees (issue 20's target); a flight that reaches the ground costs 20 plus
the seconds it fell short (`--flat-failures`: 100), one that MuJoCo cannot
fly 100.

- `--points 4`: each θ controller is m + a·sin + b·cos over 4 control points,
  a stroke and a feather in quadrature (with `--set sim.controller=fourier`
  these are sinusoids; eq. 1 stops the joint at each point);
- `--points 2`: each θ and ψ controller is m ± a, in phase or antiphase.

Prints each generation's best; writes the best genome (`--out`), its vector
(`--out`.npy, which `--start` takes back) and its flight's metrics, with its
own wings locked beside them.

    python experiments/flight_gait_search.py examples/glider.json --out G.json \\
        [--points 4] [--generations 80] [--seed 0] [--start G.json.npy] \\
        [--set sim.controller=fourier --set servo.elastic=1 ...]
"""

from __future__ import annotations

import argparse
import json

import numpy as np

from patagia.model.config import preset
from patagia.model.genome import Genome, locked_wings
from patagia.search.cmaes import CMAES
from patagia.search.optimizer import minimize
from patagia.sim import metrics
from patagia.sim.develop import develop
from patagia.sim.flight import FlightError, fly_one

SEGMENTS = 4  # the wing segments whose gait is searched
SIN, COS = np.array([0.0, 1.0, 0.0, -1.0]), np.array([1.0, 0.0, -1.0, 0.0])
BEND = 0.5  # rad: the tail bend's search range, ±


def gait(base: dict, x: np.ndarray, points: int, cycle: tuple[float, float]) -> dict:
    """`base` (a genome's dict) with the gait of vector `x` in [-1, 1]."""
    x = np.clip(x, -1.0, 1.0)
    d = json.loads(json.dumps(base))
    d["control_points"] = points
    d["cycle"] = cycle[0] + (x[0] + 1) / 2 * round(cycle[1] - cycle[0], 12)
    for s in d["segments"]:
        s["psi_controller"] = s["theta_controller"] = [0.0] * points
    k = 1
    for s in d["segments"][:SEGMENTS]:
        if points == 4:
            a, b, m = x[k:k + 3]
            s["theta_controller"] = np.clip(m + a * SIN + b * COS, -1, 1).tolist()
            k += 3
        else:
            a, m, ap, mp = x[k:k + 4]
            s["theta_controller"] = np.clip([m + a, m - a], -1, 1).tolist()
            s["psi_controller"] = np.clip([mp + ap, mp - ap], -1, 1).tolist()
            k += 4
    d["tail"]["bend"] = float(x[k]) * BEND
    return d


def size(points: int) -> int:
    return 2 + (3 if points == 4 else 4) * SEGMENTS


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("genome")
    ap.add_argument("--out", required=True)
    ap.add_argument("--points", type=int, choices=(2, 4), default=4)
    ap.add_argument("--generations", type=int, default=80)
    ap.add_argument("--population", type=int, default=16)
    ap.add_argument("--sigma", type=float, default=0.3)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--speed", type=float, default=22.0, help="start speed, m/s")
    ap.add_argument("--budget", type=float, default=180.0)
    ap.add_argument("--min-strouhal", type=float, default=0.22)
    ap.add_argument("--min-stroke", type=float, default=32.0)
    ap.add_argument("--flat-failures", action="store_true",
                    help="a flight that reaches the ground costs 100, however long it flew")
    ap.add_argument("--start", help="a vector (.npy) this script wrote, to start from")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    a = ap.parse_args()
    cfg = preset("patagia", "simulate")
    cfg.apply_overrides([f"sim.speed={a.speed}", "sim.roll_rate=0",
                         f"fitness.steps={round(a.seconds / cfg.sim.control_dt)}", *a.set])
    base = Genome.load(a.genome, cfg.genome).to_dict()

    def genome(x: np.ndarray) -> Genome:
        return Genome.from_dict(gait(base, x, a.points, cfg.genome.cycle), cfg.genome)

    def measure(g: Genome):
        c = develop(g, cfg)
        try:
            f = fly_one(c, cfg)
        except FlightError:
            return None
        return metrics.flight_metrics(c, f), f.result.mean_power_per_kg, f.result

    def short(result) -> float:
        """What a flight that did not last costs: above any sink, less the longer
        it flew (`--flat-failures`: 100, as before 2026-12-22)."""
        return 100.0 if a.flat_failures else 20.0 + (a.seconds - result.time_aloft)

    def cost(x: np.ndarray) -> float:
        got = measure(genome(x))
        if got is None:
            return 100.0
        m, power, result = got
        if result.end_reason != "timeout":
            return short(result)
        return (m["steady_sink_rate"] + 0.05 * max(0.0, power - a.budget)
                + 20.0 * max(0.0, a.min_strouhal - (m["strouhal"] or 0.0))
                + 0.2 * max(0.0, a.min_stroke - m["stroke_amplitude_deg"]))

    if a.start:
        x0 = np.load(a.start)
    else:
        x0 = np.zeros(size(a.points))
        x0[0], x0[1] = -0.5, 0.5  # a 0.3 s cycle, a root stroke of half the θ range
        x0[-1] = base["tail"]["bend"] / BEND
    start = cost(x0)
    print(f"start: {start:.3f}", flush=True)

    def each(gen: int, fs: list[float], best_x: np.ndarray, best_f: float) -> None:
        print(f"generation {gen}: best {min(fs):.3f}, so far {best_f:.3f}", flush=True)
        np.save(a.out + ".npy", best_x)

    best_x, _ = minimize(CMAES(x0, a.sigma, a.population, a.seed), cost, a.generations,
                         start, each)
    best = genome(best_x)
    best.save(a.out)
    report = {}
    for name, g in (("gait", best), ("locked", locked_wings(best))):
        got = measure(g)
        report[name] = None if got is None else got[0] | {
            "power_per_kg": got[1], "end": got[2].end_reason, "time_aloft": got[2].time_aloft}
    print(json.dumps(report))


if __name__ == "__main__":
    main()
