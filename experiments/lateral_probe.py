"""Lateral stability probe (RESULTS.md, stage 1): fly a creature on its
own gait with the tail twist held at a small constant angle, no path feedback,
and print its bank, yaw and sink over time (or, with --twist 0 --roll-rate R,
after a roll at the start). A spirally stable creature settles
in a steady gentle turn; an unstable one rolls further and further until it
dives. Stage 1 never sees this: its flights are mirror-symmetric.

    python experiments/lateral_probe.py examples/glider_aileron.json --speed 27
    python experiments/lateral_probe.py /work/s1runs/energy_seed1 --speed 35

The twist is held by a network whose only weights are a bias unit and the
tail-twist output (`patagia simulate --brain` flies the same network).
"""

from __future__ import annotations

import argparse
import math

import numpy as np


def attitude(quat: np.ndarray) -> tuple[float, float, float]:
    """Roll, pitch (positive nose down) and yaw in degrees of a w-x-y-z quaternion."""
    w, x, y, z = quat
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return math.degrees(roll), math.degrees(pitch), math.degrees(yaw)


def main() -> None:
    from patagia.model.config import Config
    from patagia.model.paths import resolve
    from patagia.runs import load_creature_genome
    from patagia.sim.evaluate import PathEvaluator

    ap = argparse.ArgumentParser()
    ap.add_argument("creature", help="genome JSON file or stage-1 run folder")
    ap.add_argument("--twist", type=float, default=0.75, help="held tail twist, degrees")
    ap.add_argument("--speed", type=float, default=35.0, help="start speed, m/s")
    ap.add_argument("--roll-rate", type=float, default=0.0,
                    help="start roll rate, rad/s (`sim.roll_rate`): with --twist 0, the "
                    "probe of a disturbance that ends, where the held twist goes on")
    ap.add_argument("--seconds", type=float, default=100.0)
    ap.add_argument("--every", type=float, default=4.0, help="print every this many s")
    a = ap.parse_args()

    cfg = Config()
    cfg.set("sim.speed", a.speed)
    cfg.set("sim.roll_rate", a.roll_rate)
    cfg.set("stage2.end_at_path_end", False)  # the path only carries the brain
    genome = load_creature_genome(a.creature, cfg)
    trainer = PathEvaluator(cfg, genome, 1)
    lay = trainer.layout
    twist_max = max(abs(v) for v in cfg.genome.tail_twist)
    frac = math.radians(a.twist) / twist_max
    if not -1 < frac < 1:
        raise SystemExit(f"--twist {a.twist:g}: expected less than the tail's "
                         f"{math.degrees(twist_max):g} degrees")
    w1 = np.zeros((lay.n_hidden, lay.n_in))
    w2 = np.zeros((lay.n_out, lay.n_hidden))
    w1[0, lay.n_in - 1] = 10.0  # a bias unit: bipolar sigmoid(10) = 0.99991
    hidden = 2.0 / (1.0 + math.exp(-10.0)) - 1.0
    w2[2 * lay.n_dofs + 1, 0] = math.log((1 + frac) / (1 - frac)) / hidden  # tail twist
    steps = int(round(a.seconds / cfg.sim.control_dt))
    _, flights = trainer.evaluate([np.concatenate([w1.ravel(), w2.ravel()])],
                                  [resolve("straight", cfg.stage2.path_glide_ratio)],
                                  check_time=a.seconds, steps=steps, record=True)
    r = flights[0]
    rec = r.recording
    q, v, t = (np.asarray(rec[k]) for k in ("qpos", "qvel", "time"))
    tail = np.degrees(np.asarray(rec["tail_pose"])[-1, 1])
    print(f"{a.creature}: tail twist held at {tail:.3f} deg, start {a.speed:g} m/s, "
          f"rolling at {a.roll_rate:g} rad/s")
    print("| t (s) | altitude (m) | speed (m/s) | vertical speed (m/s) | bank (deg) | "
          "pitch (deg) | heading (deg) |")
    print("|---|---|---|---|---|---|---|")
    every = max(1, int(round(a.every / cfg.sim.control_dt)))
    for i in range(0, len(t), every):
        roll, pitch, yaw = attitude(q[i, 3:7])
        print(f"| {t[i]:.1f} | {q[i, 2]:.1f} | {np.linalg.norm(v[i, :3]):.1f} | "
              f"{v[i, 2]:.1f} | {roll:.1f} | {pitch:.1f} | {yaw:.1f} |")
    print(f"end: {r.end_reason} at {r.time_aloft:.2f} s")


if __name__ == "__main__":
    main()
