"""Search a creature's gait in the wind tunnel for thrust: can any gait of
these wings make flapping pay?

CMA-ES (`patagia.search.cmaes`) searches every controller point of the
creature (θ and ψ of each segment, both wings alike, as in a genome) and its
cycle, from its own gait, for the most *equivalent thrust* at `--speed` and
`--pitch` in the tunnel (`sim/tunnel.py`, as `patagia tunnel`):

    T_eq = T + (L − L_locked) / (L/D)_locked

the cycle-mean thrust T plus the lift gained over the same wings locked at
their mean pose, converted to the drag it would cost the locked glide to make
that lift (its own lift-to-drag ratio). A gait that pays has T_eq above the
locked glide's thrust (its drag, negative). Servo power above `--budget` W/kg
costs `--power-weight` N per W/kg. Prints every generation's best, and the
best gait's figures against the locked glide's; writes the best genome.

    python experiments/tunnel_gait_search.py GENOME --out BEST.json --speed 27 \
        --pitch 5 [--generations 30] [--population 16] [--budget 200] \
        [--start-stroke AMPLITUDE CYCLE] [--set K=V ...]
"""

from __future__ import annotations

import argparse
import dataclasses
import json

import numpy as np

from patagia.model.config import Config
from patagia.model.genome import Genome, locked_wings
from patagia.search.cmaes import CMAES
from patagia.search.optimizer import minimize
from patagia.sim.develop import develop
from patagia.sim.flight import FlightError
from patagia.sim.tunnel import run_tunnel


def gait_vector(g: Genome, cycle: tuple[float, float]) -> np.ndarray:
    """Every controller point (θ then ψ, segment by segment) and the cycle
    mapped to [-1, 1] over its range."""
    lo, hi = cycle
    pts = [p for s in g.segments for p in (*s.theta_controller, *s.psi_controller)]
    return np.array([*pts, 2 * (g.cycle - lo) / (hi - lo) - 1])


def with_gait(g: Genome, x: np.ndarray, cycle: tuple[float, float]) -> Genome:
    """`g` with the gait of `gait_vector` `x`, clipped to the genome's ranges."""
    x = np.clip(x, -1.0, 1.0)
    n, segments = g.control_points, []
    for i, s in enumerate(g.segments):
        k = 2 * n * i
        segments.append(dataclasses.replace(s, theta_controller=x[k:k + n].tolist(),
                                            psi_controller=x[k + n:k + 2 * n].tolist()))
    lo, hi = cycle
    return dataclasses.replace(g, segments=segments, cycle=float(lo + (x[-1] + 1) / 2 * (hi - lo)))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("genome")
    ap.add_argument("--out", required=True)
    ap.add_argument("--speed", type=float, default=27.0)
    ap.add_argument("--pitch", type=float, default=5.0)
    ap.add_argument("--seconds", type=float, default=4.0)
    ap.add_argument("--generations", type=int, default=30)
    ap.add_argument("--population", type=int, default=16)
    ap.add_argument("--sigma", type=float, default=0.3)
    ap.add_argument("--budget", type=float, default=200.0)
    ap.add_argument("--power-weight", type=float, default=2.0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--start-stroke", type=float, nargs=2, metavar=("AMPLITUDE", "CYCLE"),
                    help="start from a root θ stroke (experiments/flap_tunnel.py) instead")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    a = ap.parse_args()
    cfg = Config()
    cfg.apply_overrides(a.set)
    genome = Genome.load(a.genome, cfg.genome)
    cycle = cfg.genome.cycle
    locked = run_tunnel(develop(locked_wings(genome), cfg), cfg, a.speed, a.pitch,
                        a.seconds).result
    glide = locked.lift.mean / -locked.thrust.mean  # the locked glide's L/D

    def measure(g: Genome):
        try:
            r = run_tunnel(develop(g, cfg), cfg, a.speed, a.pitch, a.seconds).result
        except FlightError:
            return None
        t_eq = r.thrust.mean + (r.lift.mean - locked.lift.mean) / glide
        return r, t_eq

    def cost(x: np.ndarray) -> float:
        m = measure(with_gait(genome, x, cycle))
        if m is None:
            return 1e6
        r, t_eq = m
        return -t_eq + a.power_weight * max(0.0, r.power_per_kg.mean - a.budget)

    start = genome
    if a.start_stroke:
        from flap_tunnel import with_stroke  # this script's neighbour in experiments/

        start = with_stroke(genome, *a.start_stroke)
    x0 = gait_vector(start, cycle)
    start_cost = cost(x0)
    print(f"locked: lift {locked.lift.mean:.0f} N, thrust {locked.thrust.mean:.1f} N, "
          f"L/D {glide:.2f}, weight {locked.weight:.0f} N; start gait: cost {start_cost:.1f}",
          flush=True)

    def each(gen: int, fs: list[float], best_x: np.ndarray, best_f: float) -> None:
        print(f"generation {gen}: best {min(fs):.1f}, so far {best_f:.1f}", flush=True)

    best_x, _ = minimize(CMAES(x0, a.sigma, a.population, a.seed), cost, a.generations,
                         start_cost, each)
    best = with_gait(genome, best_x, cycle)
    best.save(a.out)
    r, t_eq = measure(best)
    print(json.dumps({
        "locked": {"lift": locked.lift.mean, "thrust": locked.thrust.mean,
                   "power_per_kg": locked.power_per_kg.mean},
        "best": {"lift": r.lift.mean, "thrust": r.thrust.mean, "equivalent_thrust": t_eq,
                 "power_per_kg": r.power_per_kg.mean, "cycle": best.cycle},
        "gain": t_eq - locked.thrust.mean, "weight": locked.weight}))


if __name__ == "__main__":
    main()
