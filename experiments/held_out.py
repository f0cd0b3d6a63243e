"""Fly a trained brain on held-out random paths and on the built-in paths.

The held-out paths are `paths.held_out_path(i, difficulty)` (random paths of
the seeds [10000, i]), i = 0..N-1, tilted at the brain's own
`stage2.path_glide_ratio`: `patagia train --paths random:K` draws its paths
from `default_rng([seed, generation, 2])`, so no training run sees them.
Each flight is flown as `patagia simulate CREATURE --brain BRAIN --path FILE`
would fly it (the brain's own config, its stage2.steps, ending at the path's
end). Prints one row per path and a summary (completed: completion >= 0.95),
and writes a figure of every flight against its path (top view and height) to
look at.

    python experiments/held_out.py --brain RUN2 --out OUT [--n 20] [--builtins]
        [--set sim.substep=0.0025]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from patagia.model.config import Config
from patagia.model.paths import BUILTIN_NAMES, FOLLOWED, builtin, held_out_path
from patagia.runs import brain_config, load_brain
from patagia.sim.develop import develop
from patagia.sim.flight import fly_one


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--brain", required=True, help="stage-2 run folder or brain file")
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--n", type=int, default=20)
    ap.add_argument("--difficulty", type=float, default=0.5)
    ap.add_argument("--builtins", action="store_true", help="also every built-in path")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="on top of the brain's config (e.g. sim.substep=0.0025, to check "
                         "that a figure is converged)")
    a = ap.parse_args()
    cfg = brain_config(a.brain, Config()) or Config()
    cfg.apply_overrides(a.set)
    cfg.validate()
    brain = load_brain(a.brain, cfg)
    creature = develop(brain.genome, cfg)
    glide = cfg.stage2.path_glide_ratio
    paths = [held_out_path(i, a.difficulty, glide) for i in range(a.n)]
    names = [f"held-out {i}" for i in range(a.n)]
    if a.builtins:
        paths += [builtin(n, glide) for n in BUILTIN_NAMES]
        names += list(BUILTIN_NAMES)
    a.out.mkdir(parents=True, exist_ok=True)
    rows, flights = [], []
    for name, path in zip(names, paths, strict=True):
        f = fly_one(creature, cfg, None, brain, path)
        m = f.result.path_metrics()
        rows.append({"path": name, "completion": m["completion"],
                     "mean_distance": m["mean_path_distance"],
                     "max_distance": m["max_path_distance"], "end": f.result.end_reason,
                     "heading_failure": m["heading_failure"], "length": path.length})
        flights.append(f)
        print(json.dumps(rows[-1]), flush=True)
    held = rows[:a.n]
    done = [r for r in held if r["completion"] >= FOLLOWED]
    summary = {"held_out": a.n, "completed": len(done),
               "mean_distance_all": float(np.mean([r["mean_distance"] for r in held])),
               "mean_distance_completed": float(np.mean([r["mean_distance"] for r in done]))
               if done else None}
    print(json.dumps(summary))
    (a.out / "held_out.json").write_text(json.dumps({"rows": rows, "summary": summary},
                                                    indent=1))
    _figure(names, flights, a.out / "held_out.png")


def _figure(names, flights, out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cols = 5
    rows = (len(flights) + cols - 1) // cols
    fig, axes = plt.subplots(rows, cols, figsize=(4 * cols, 3.6 * rows), squeeze=False)
    for ax, name, f in zip(axes.ravel(), names, flights, strict=False):
        p, w = f.sound().position, f.path_world
        ax.plot(w[:, 0], w[:, 1], "k-", lw=1.0, label="path")
        ax.plot(p[:, 0], p[:, 1], "r-", lw=0.8, label="flight")
        m = f.result
        ax.set_title(f"{name}: {m.completion:.2f} / {m.mean_path_distance:.1f} m", fontsize=9)
        ax.set_aspect("equal", "datalim")
        ax.tick_params(labelsize=6)
    for ax in axes.ravel()[len(flights):]:
        ax.axis("off")
    fig.tight_layout()
    fig.savefig(out, dpi=80)
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
