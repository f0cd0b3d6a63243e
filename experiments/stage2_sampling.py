"""How random stage-2 networks fly the course: 40 weight vectors drawn with given
per-layer spreads, flown 130 s each; counts heading failures and ground hits.

    python experiments/stage2_sampling.py --gyro gravity --hidden-ratio 0.1 \
        --w1 1.0 --w2 1.0 [--twist-deg 30 --bend-deg 30] [--speed 50]
"""

from __future__ import annotations

import argparse
import json
import math
import time

import numpy as np

from patagia.model.config import Config
from patagia.model.genome import Genome
from patagia.model.paths import resolve
from patagia.sim.evaluate import PathEvaluator


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--creature", default="examples/glider.json")
    ap.add_argument("--gyro", default="gravity", choices=["rate", "gravity"])
    ap.add_argument("--hidden-ratio", type=float, default=0.1)
    ap.add_argument("--w1", type=float, default=1.0, help="std of the input-to-hidden weights")
    ap.add_argument("--w2", type=float, default=1.0, help="std of the hidden-to-output weights")
    ap.add_argument("--twist-deg", type=float, default=30.0)
    ap.add_argument("--bend-deg", type=float, default=30.0)
    ap.add_argument("--speed", type=float, default=50.0)
    ap.add_argument("--count", type=int, default=40)
    a = ap.parse_args()
    cfg = Config()
    cfg.stage2.gyro, cfg.stage2.hidden_ratio, cfg.sim.speed = a.gyro, a.hidden_ratio, a.speed
    tw, bd = math.radians(a.twist_deg), math.radians(a.bend_deg)
    cfg.genome.tail_twist, cfg.genome.tail_bend = (-tw, tw), (-bd, bd)
    with open(a.creature) as f:
        genome = Genome.from_dict(json.load(f), cfg.genome)
    trainer = PathEvaluator(cfg, genome, 2)
    lay = trainer.layout
    k = lay.n_hidden * lay.n_in
    rng = np.random.default_rng(0)
    weights = [np.concatenate([rng.normal(0, a.w1, k), rng.normal(0, a.w2, lay.n_weights - k)])
               for _ in range(a.count)]
    t0 = time.time()
    _, res = trainer.evaluate(weights, [resolve("course", cfg.stage2.path_glide_ratio)],
                              check_time=130.0, steps=2600)
    failed = [r.heading_failure or r.end_reason == "ground" for r in res]
    dist = np.array([r.mean_path_distance for r in res])
    print(json.dumps({"weights": lay.n_weights, "seconds": round(time.time() - t0, 1),
                      "failed_or_ground": int(sum(failed)), "of": a.count,
                      "ground": sum(r.end_reason == "ground" for r in res),
                      "median_mean_distance": round(float(np.median(dist)), 1),
                      "best_survivor_distance": round(float(min(
                          (d for d, f in zip(dist, failed, strict=True) if not f),
                          default=float("nan"))), 1)}))


if __name__ == "__main__":
    main()
