"""`patagia demo`: from nothing to videos in a few minutes — a small stage 1
with its video, strip and plots; then, where the creature it bred glides, a
small stage 2 on one turn; and a creature following a path, in a video, a strip
and plots: the demo's own when its stage 2 learnt the turn, else (saying so)
the shipped evolved creature with its course brain. Then the `patagia view`
line to run. It only chains the public commands, so what it shows is what a
user gets from them."""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from ..errors import InputError
from .common import SEED, WORKERS

# (stage-1 population, generations, steps), (stage-2 population, generations), video s
BUDGETS = {
    "default": ((40, 8, 400), (12, 8), 12.0),
    "quick": ((8, 2, 60), (4, 2), 1.0),
}
OWN_PATH = "left"  # the demo's own stage 2: one turn, which a small search can learn
# the shipped creature and brain the demo shows where its budget bred no follower
EXAMPLES = Path(__file__).resolve().parents[3] / "examples"
# (bred by the plain `patagia evolve --seed 12`, trained by the plain `patagia train`)
SHIPPED = ("default_seed12.json", "default_seed12_course_brain.json", "course")


def _run(argv: list[str]) -> None:
    from .main import main

    print("$ patagia " + " ".join(argv), flush=True)
    code = main(argv)
    if code != 0:
        raise SystemExit(code)


def _completion(run: Path) -> float:
    """The best completion a stage-2 run's last generation reached."""
    from ..runs import read_history

    return float(read_history(run / "history.csv")["best_completion"][-1])


def demo(out: Path, quick: bool = False, seed: int = 1, workers: int = 2,
         overwrite: bool = False) -> dict[str, Path]:
    from ..runs import read_trim

    (p1, g1, s1), (p2, g2), seconds = BUDGETS["quick" if quick else "default"]
    out.mkdir(parents=True, exist_ok=True)
    s1_dir, s2_dir, media = out / "stage1", out / "stage2", out / "media"
    media.mkdir(exist_ok=True)
    flags = ["--overwrite"] if overwrite else []
    if not overwrite and any(p.exists() for p in (s1_dir, s2_dir)):
        raise InputError(f"demo folder {out} already holds runs: pass --overwrite to redo them")
    t0 = time.time()
    _run(["evolve", "--out", str(s1_dir), "--seed", str(seed), "--workers", str(workers),
          "--set", f"ga.population={p1}", "--set", f"ga.generations={g1}",
          "--set", f"fitness.steps={s1}", *flags])
    files = {"video": media / "flight.mp4", "strip": media / "strip.png",
             "plots": media / "plots", "path_video": media / "path.mp4",
             "path_strip": media / "path_strip.png", "path_plots": media / "path_plots"}
    _run(["render", str(s1_dir), "--seconds", str(seconds), "-o", str(files["video"])])
    _run(["render", str(s1_dir), "--seconds", str(max(seconds, 3.0)), "--strip",
          "-o", str(files["strip"])])
    _run(["plot", str(s1_dir), "-o", str(files["plots"])])
    trim = read_trim(s1_dir)
    follower = None
    if trim is not None and trim.aloft and trim.spirally_stable:
        _run(["train", "--creature", str(s1_dir), "--path", OWN_PATH, "--out", str(s2_dir),
              "--seed", str(seed), "--workers", str(workers), "--quiet",
              "--set", f"stage2.population={p2}", "--set", f"stage2.generations={g2}",
              *flags])
        from ..model.paths import FOLLOWED

        done = _completion(s2_dir)
        if done >= FOLLOWED:
            follower = (str(s1_dir), str(s2_dir), OWN_PATH)
        else:
            print(f"\nThe demo's stage 2 ({p2} x {g2}) reached {done:.0%} of the {OWN_PATH!r} "
                  "path: not yet a path follower.")
    else:
        why = "no trim was recorded" if trim is None else trim.summary()
        print(f"\nThe demo's small stage-1 budget ({p1} x {g1}, {s1 * 0.05:g} s flights) "
              f"bred no glider that stays aloft 100 s and keeps level ({why}); the "
              "default `patagia evolve` (100 x 70) breeds one on most seeds "
              "(benchmarks/RESULTS.md).")
    if follower is None:
        creature, brain, path = (str(EXAMPLES / f) for f in SHIPPED)
        if not Path(creature).is_file():
            raise InputError(f"the shipped example {creature} is missing: the demo runs "
                             "from a checkout of the repository")
        follower = (creature, brain, SHIPPED[2])
        print(f"Stage 2 below flies the shipped evolved creature examples/{SHIPPED[0]} with "
              f"its brain examples/{SHIPPED[1]} (made by `patagia train`: examples/README.md) "
              f"on the {SHIPPED[2]!r} path.\n")
    creature, brain, path = follower
    flown = ["--brain", brain, "--path", path]
    _run(["render", creature, *flown, "--fps", "10" if not quick else "30",
          *(["--seconds", str(seconds)] if quick else []), "-o", str(files["path_video"])])
    _run(["render", creature, *flown, "--strip", *(["--seconds", "3"] if quick else []),
          "-o", str(files["path_strip"])])
    _run(["plot", creature, *flown, *(["--seconds", str(seconds)] if quick else []),
          "-o", str(files["path_plots"])])
    print(f"\ndemo done in {time.time() - t0:.0f} s: stage 1 in {s1_dir}"
          + (f", stage 2 in {s2_dir}" if s2_dir.exists() else ""))
    for name, f in files.items():
        print(f"  {name:>10}: {f}")
    print(f"watch it in a browser:  patagia view {creature} --brain {brain} --path {path}")
    return files


def cmd_demo(args: argparse.Namespace) -> int:
    demo(Path(args.out), quick=args.quick, seed=args.seed, workers=args.workers,
         overwrite=args.overwrite)
    return 0


def register_cli(sub, common) -> None:
    p = sub.add_parser("demo", help="small stage 1 + stage 2, then video, strip and plots")
    p.add_argument("--out", default="demo", help="folder for the runs and media (default: demo)")
    p.add_argument("--seed", type=SEED, default=1)
    p.add_argument("--workers", type=WORKERS, default=2)
    p.add_argument("--quick", action="store_true", help="a tiny budget (for tests)")
    p.add_argument("--overwrite", action="store_true", help="redo runs already in --out")
    p.set_defaults(func=cmd_demo)
