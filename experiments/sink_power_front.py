"""The sink-versus-power front of evolved creatures, and does flapping help?

Each creature (a genome file, or a stage-1 run folder: its best, flown with the
run's own config) is flown 100 s from its start speed with `patagia simulate
CREATURE --seconds 100 --json --set sim.roll_rate=0`, once with its gait and once
with `--lock-wings` (every wing joint held at its gait's mean pose). Each row
gives the steady part's sink rate and the converged servo power
(`mean_power_per_kg`), the stroke and Strouhal number, and how the flight ended.
With `--check-substep` every flight is flown again at a 0.0025 s substep, to tell
whether its figures are converged.

Prints one JSON row per flight and a markdown table; writes front.json and
front.png (sink against power, each creature's gait and locked glide joined by
a line; the front is the gaits that no other gait beats in both).

    python experiments/sink_power_front.py CREATURE... --out OUT [--check-substep]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

FIGURES = ("end_reason", "time_aloft", "steady_sink_rate", "steady_glide_ratio",
           "steady_speed", "mean_power_per_kg", "stroke_amplitude_deg", "wingbeat_hz",
           "strouhal")


def simulate(creature: str, seconds: float, extra: list[str]) -> dict:
    cmd = [sys.executable, "-m", "patagia.cli", "simulate", creature, "--seconds", str(seconds),
           "--json", "--set", "sim.roll_rate=0", *extra]
    out = subprocess.run(cmd, capture_output=True, text=True, check=False)
    if out.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)}: {out.stderr.strip()}")
    metrics = json.loads(out.stdout)
    return {k: metrics.get(k) for k in FIGURES}


def front(points: list[tuple[float, float]]) -> list[int]:
    """Indices of the points (power, sink) no other point beats in both."""
    keep = []
    for i, (p, s) in enumerate(points):
        if not any((q <= p and t <= s) and (q, t) != (p, s) for q, t in points):
            keep.append(i)
    return sorted(keep, key=lambda i: points[i][0])


def figure(rows: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7.5, 5))
    floor = 1e-3  # a locked glide does almost no work: drawn at the axis' floor
    gaits = [r for r in rows if not r["locked"]]
    for r in gaits:
        locked = next((x for x in rows if x["locked"] and x["name"] == r["name"]), None)
        x, y = max(r["mean_power_per_kg"], floor), r["steady_sink_rate"]
        flaps = (r["stroke_amplitude_deg"] or 0) >= 30
        ax.scatter([x], [y], marker="o", s=40, color="C3" if flaps else "C0", zorder=3)
        ax.annotate(r["name"], (x, y), fontsize=7, xytext=(4, 3), textcoords="offset points")
        if locked is not None:
            lx = max(locked["mean_power_per_kg"], floor)
            ax.plot([x, lx], [y, locked["steady_sink_rate"]], color="0.7", lw=0.8, zorder=1)
            ax.scatter([lx], [locked["steady_sink_rate"]], marker="o", s=30,
                       facecolors="none", edgecolors="0.4", zorder=2)
    idx = front([(max(r["mean_power_per_kg"], floor), r["steady_sink_rate"]) for r in gaits])
    ax.step([max(gaits[i]["mean_power_per_kg"], floor) for i in idx],
            [gaits[i]["steady_sink_rate"] for i in idx], where="post", color="C2", lw=1.5,
            label="front of the gaits")
    ax.scatter([], [], marker="o", color="C0", label="gait, stroke < 30°")
    ax.scatter([], [], marker="o", color="C3", label="gait, stroke ≥ 30°")
    ax.scatter([], [], marker="o", facecolors="none", edgecolors="0.4",
               label="the same wings locked")
    ax.set_xscale("log")
    ax.set_xlabel("servo power, W/kg (mean over the flight)")
    ax.set_ylabel("steady sink rate, m/s (down)")
    ax.set_title("Sink against servo power")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=130)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("creatures", nargs="+", help="genome files or stage-1 run folders")
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--seconds", type=float, default=100.0)
    ap.add_argument("--check-substep", action="store_true",
                    help="fly each again at a 0.0025 s substep")
    a = ap.parse_args()
    a.out.mkdir(parents=True, exist_ok=True)
    rows = []
    for creature in a.creatures:
        name = Path(creature).stem if creature.endswith(".json") else Path(creature).name
        for locked in (False, True):
            extra = ["--lock-wings"] if locked else []
            row = {"name": name, "creature": creature, "locked": locked,
                   **simulate(creature, a.seconds, extra)}
            if a.check_substep:
                fine = simulate(creature, a.seconds, extra + ["--set", "sim.substep=0.0025"])
                row["fine"] = {k: fine[k] for k in ("end_reason", "steady_sink_rate",
                                                    "mean_power_per_kg")}
            rows.append(row)
            print(json.dumps(row), flush=True)
    (a.out / "front.json").write_text(json.dumps(rows, indent=1))
    figure(rows, a.out / "front.png")
    print("| creature | wings | end | steady sink (m/s) | W/kg | stroke | St |"
          + ("  (0.005 / 0.0025 s)" if a.check_substep else ""))
    print("|---|---|---|---|---|---|---|")
    for r in rows:
        end = f"{a.seconds:g} s" if r["end_reason"] == "timeout" else \
            f"{r['end_reason']} at {r['time_aloft']:.1f} s"
        st = "-" if r["strouhal"] is None else f"{r['strouhal']:.3f}"
        sink, power = f"{r['steady_sink_rate']:.2f}", f"{r['mean_power_per_kg']:.3g}"
        if "fine" in r:  # at 0.0025 s
            sink += f" / {r['fine']['steady_sink_rate']:.2f}"
            power += f" / {r['fine']['mean_power_per_kg']:.3g}"
        print(f"| {r['name']} | {'locked' if r['locked'] else 'gait'} | {end} | {sink} | "
              f"{power} | {r['stroke_amplitude_deg']:.1f}° | {st} |")


if __name__ == "__main__":
    main()
