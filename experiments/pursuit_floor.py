"""How far the target-point rule alone keeps a flyer from the path (issue 4).

A point flies at constant speed v and turns toward stage 2's target point (the
C++ rule of cpp/path.h: the closest point plus |v| * tau along the path), at
most at a banked turn's rate g * tan(bank) / v. It has no dynamics and no lag:
it is the ideal pure-pursuit follower of the rule. A network sees the same target
and may do better than pure pursuit (it can lead a turn), but the figures show
how the lookahead |v| * tau sets the difficulty: the rule cuts corners by about
R (1 - cos(L / R)) on a turn of radius R, with L = |v| * tau, at steady state
(`--check`: within 2% at the 0.05 s control step, 0.4% at 0.01 s).

    python experiments/pursuit_floor.py --paths course left s-curve \
        --speeds 27 35.7 37.5 --taus 2 3 3.5 4 5 --glide-ratio 5
    python experiments/pursuit_floor.py --check    # a long circle against the closed form
"""

from __future__ import annotations

import argparse

import numpy as np

G = 9.81
ALTITUDE = 1000.0


def pursue(path, speed: float, tau: float, bank_max_deg: float = 60.0, dt: float = 0.05,
           seconds: float = 600.0) -> np.ndarray:
    """Distances to the path (m), one a step, of the ideal follower of `path`
    (a patagia.model.paths.FlightPath) until it reaches the path's end."""
    from patagia.model.config import Config
    from patagia.sim.episode import core_path

    cfg = Config()
    cfg.sim.altitude, cfg.stage2.target_time = ALTITUDE, tau
    core = core_path(path, cfg)
    p = np.array([0.0, 0.0, ALTITUDE])
    d = np.array([1.0, 0.0, 0.0])  # a path starts along +x
    rate = G * np.tan(np.radians(bank_max_deg)) / speed
    seg, out = 0, []
    for _ in range(int(seconds / dt)):
        seg, s, dist, _point = core.closest_point(p, seg)
        out.append(dist)
        if s >= core.length - 1e-6:
            break
        want = np.asarray(core.target_point(p, seg, speed)) - p
        want /= np.linalg.norm(want)
        angle = np.arccos(np.clip(d @ want, -1.0, 1.0))
        if angle > 1e-12:  # turn toward the target, at most rate * dt
            k = min(1.0, rate * dt / angle)
            d = d + k * (want - d)
            d /= np.linalg.norm(d)
        p = p + speed * dt * d
    return np.asarray(out)


def circle(radius: float, turns: float = 1.5, n: int = 2000):
    """A level circle to the left, starting along +x, as a path."""
    from patagia.model.paths import FlightPath

    a = np.linspace(0.0, 2 * np.pi * turns, n)
    w = np.stack([radius * np.sin(a), radius * (1 - np.cos(a)), np.zeros_like(a)], axis=1)
    return FlightPath("circle", w)


def steady_part(distances: np.ndarray, tau: float, dt: float = 0.05) -> np.ndarray:
    """The distances of a circle's steady state: past its first third, and
    before the target stops at the path's end (tau + 10 s from it)."""
    return distances[len(distances) // 3: len(distances) - int((tau + 10.0) / dt)]


def steady_offset(radius: float, lookahead: float) -> float:
    """Pure pursuit of a point `lookahead` ahead along a circle of `radius`:
    the follower circles inside it at radius R cos(L / R)."""
    return radius * (1.0 - np.cos(lookahead / radius))


def main() -> None:
    from patagia.model.paths import resolve

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--paths", nargs="+", default=["course", "left", "s-curve"])
    ap.add_argument("--speeds", type=float, nargs="+", default=[27.0, 35.7, 37.5])
    ap.add_argument("--taus", type=float, nargs="+", default=[2.0, 3.0, 3.5, 4.0, 5.0])
    ap.add_argument("--glide-ratio", type=float, default=5.0)
    ap.add_argument("--bank", type=float, default=60.0, help="bank limit, degrees")
    ap.add_argument("--check", action="store_true",
                    help="fly a long circle and compare with the closed form")
    a = ap.parse_args()
    if a.check:
        for radius, speed, tau in ((300.0, 30.0, 3.0), (300.0, 30.0, 5.0), (500.0, 36.0, 4.0)):
            steady = steady_part(pursue(circle(radius, turns=3.0), speed, tau, a.bank), tau)
            print(f"R {radius:g} m, v {speed:g} m/s, tau {tau:g} s: steady "
                  f"{steady.mean():.2f} ± {steady.std():.2f} m, closed form "
                  f"{steady_offset(radius, speed * tau):.2f} m")
        return
    print("| path | v (m/s) | " + " | ".join(f"τ = {t:g} s" for t in a.taus) + " |")
    print("|---|---|" + "---|" * len(a.taus))
    for spec in a.paths:
        path = resolve(spec, a.glide_ratio)
        for v in a.speeds:
            cells = []
            for tau in a.taus:
                d = pursue(path, v, tau, a.bank)
                cells.append(f"{d.mean():.1f} / {d.max():.0f}")
            print(f"| {spec} | {v:g} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
