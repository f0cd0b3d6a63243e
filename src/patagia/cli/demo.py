"""`patagia demo`: from nothing to a video in a few minutes — a small stage 1,
a small stage 2 on a short path, then the video, the strip, the plots and the
`patagia view` line to run. It only chains the public commands, so what it
shows is what a user gets from them."""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from ..errors import InputError
from .common import SEED, WORKERS

# (stage-1 population, generations, steps), (stage-2 population, generations, steps), video s
BUDGETS = {
    "default": ((40, 8, 400), (30, 8, 600), 12.0),
    "quick": ((8, 2, 60), (6, 2, 80), 1.0),
}


def _run(argv: list[str]) -> None:
    from .main import main

    print("$ patagia " + " ".join(argv), flush=True)
    code = main(argv)
    if code != 0:
        raise SystemExit(code)


def demo(out: Path, quick: bool = False, seed: int = 1, workers: int = 2,
         overwrite: bool = False) -> dict[str, Path]:
    (p1, g1, s1), (p2, g2, s2), seconds = BUDGETS["quick" if quick else "default"]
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
    _run(["train", "--creature", str(s1_dir), "--path", "left", "--out", str(s2_dir),
          "--seed", str(seed), "--workers", str(workers), "--quiet",
          "--set", f"stage2.population={p2}", "--set", f"stage2.generations={g2}",
          "--set", f"stage2.steps={s2}", *flags])
    files = {"video": media / "flight.mp4", "path_video": media / "path.mp4",
             "strip": media / "strip.png", "plots": media / "plots"}
    _run(["render", str(s1_dir), "--seconds", str(seconds), "-o", str(files["video"])])
    _run(["render", str(s1_dir), "--brain", str(s2_dir), "--path", "left",
          "--seconds", str(seconds), "-o", str(files["path_video"])])
    _run(["render", str(s1_dir), "--seconds", str(max(seconds, 3.0)), "--strip",
          "-o", str(files["strip"])])
    _run(["plot", str(s1_dir), "-o", str(files["plots"])])
    print(f"\ndemo done in {time.time() - t0:.0f} s: stage 1 in {s1_dir}, stage 2 in {s2_dir}")
    for name, f in files.items():
        print(f"  {name:>10}: {f}")
    print(f"watch it in a browser:  patagia view {s1_dir} --brain {s2_dir} --path left")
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
