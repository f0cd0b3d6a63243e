"""Can a stroke make thrust? A creature's wings in the wind tunnel with a
hand-set flapping stroke on the wing-root θ joints.

The creature's own gait is kept on every other joint; each root θ controller is
replaced by a stroke of `amplitude` (a fraction of the θ range, 45°) about its
gait's mean, `m + a·cos(2π k / n)` at its n control points, with the genome's
cycle set to `cycle` s. Each is held in the tunnel (`sim/tunnel.py`, as
`patagia tunnel`) at `--speed` and `--pitch`, and its cycle-mean lift, thrust
and servo power are printed beside the same wings locked at their mean pose.

    python experiments/flap_tunnel.py GENOME --speed 27 --pitch 0 \
        --cycles 0.2 0.3 0.45 --amplitudes 0.4 0.8 [--set KEY=VALUE ...]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math

from patagia.model.config import Config
from patagia.model.genome import Genome, locked_wings
from patagia.sim.develop import develop
from patagia.sim.tunnel import run_tunnel


def with_stroke(genome: Genome, amplitude: float, cycle: float) -> Genome:
    """`genome` with a stroke of `amplitude` on its root θ (its first
    segment's θ controller, which both wings share) and cycle `cycle`."""
    first = genome.segments[0]
    pts = first.theta_controller
    m = sum(pts) / len(pts)
    stroke = [max(-1.0, min(1.0, m + amplitude * math.cos(2 * math.pi * k / len(pts))))
              for k in range(len(pts))]
    segments = [dataclasses.replace(first, theta_controller=stroke), *genome.segments[1:]]
    return dataclasses.replace(genome, cycle=cycle, segments=segments)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("genome")
    ap.add_argument("--speed", type=float, default=27.0)
    ap.add_argument("--pitch", type=float, nargs="+", default=[0.0])
    ap.add_argument("--cycles", type=float, nargs="+", default=[0.2, 0.3, 0.45])
    ap.add_argument("--amplitudes", type=float, nargs="+", default=[0.4, 0.8])
    ap.add_argument("--seconds", type=float, default=6.0)
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    a = ap.parse_args()
    cfg = Config()
    cfg.apply_overrides(a.set)
    genome = Genome.load(a.genome, cfg.genome)
    print("| pitch | gait | lift (N) | thrust (N) | servo W/kg |")
    print("|---|---|---|---|---|")
    for pitch in a.pitch:
        locked = run_tunnel(develop(locked_wings(genome), cfg), cfg, a.speed, pitch,
                            a.seconds).result
        rows = [("locked", locked)]
        for cycle in a.cycles:
            for amp in a.amplitudes:
                r = run_tunnel(develop(with_stroke(genome, amp, cycle), cfg), cfg, a.speed,
                               pitch, a.seconds).result
                rows.append((f"cycle {cycle:g} s, stroke {amp:g}", r))
        for name, r in rows:
            print(f"| {pitch:g}° | {name} | {r.lift.mean:.0f} ± {r.lift.std:.0f} | "
                  f"{r.thrust.mean:.1f} ± {r.thrust.std:.0f} | {r.power_per_kg.mean:.1f} |",
                  flush=True)
    print(json.dumps({"weight": locked.weight, "speed": a.speed}))


if __name__ == "__main__":
    main()
