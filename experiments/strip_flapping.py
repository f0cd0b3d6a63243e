"""Can a flapping wing pay in the paper's aerodynamics at all? A strip-theory
(blade-element) model of one rectangular wing with the lift and drag curves
of DESIGN §2.4 (`sim/pyloop.py: coefficients`, the Python loop's, which agree
with the core to 1e-12), no MuJoCo and no inertia.

The wing (span `--span`, chord `--chord`) flies at `--speed`; it flaps about
its root by φ(t) = Φ cos ωt and each strip at radius r pitches by
θ(r, t) = θ0 + θ1 (r / span) sin(ωt + ψ) (θ0 its mean angle of attack). Each
strip's angle of attack and dynamic pressure come from the forward speed and
its flapping speed r φ'; its lift (across the flow) and drag (along it) are
eqs. 2-3. Per gait it prints the cycle-mean lift, thrust and the positive
work rate of the root torque (what `mean_power_per_kg` would count of the
aerodynamic load alone), and the equivalent-thrust gain over the same wing
held at its best glide (T − T_glide + (L − L_glide) / (L/D)_glide, as
experiments/tunnel_gait_search.py), for three kinds of stroke:

- heave: no pitching (θ1 = 0);
- in phase: pitching with the stroke's position (ψ = ±90°), what eq. 1's
  2-point controllers give;
- quadrature: pitching with the stroke's speed (any ψ), what feathering needs.

Each gait's θ0, θ1 and ψ are searched (`patagia.search.cmaes`) for the
largest gain at a lift at least the glide's.

    python experiments/strip_flapping.py [--speed 22 --span 1.5 --chord 0.5]
"""

from __future__ import annotations

import argparse
import math

import numpy as np

from patagia.model.config import Config
from patagia.search.cmaes import CMAES
from patagia.search.optimizer import minimize
from patagia.sim.episode import aero_params
from patagia.sim.pyloop import coefficients


def wing(p, rho: float, speed: float, span: float, chord: float, stroke: float, freq: float,
         theta0: float, theta1: float, phase: float, strips: int = 40, samples: int = 200):
    """(lift, thrust, positive root power) of the wing, cycle means: N, N, W."""
    r = (np.arange(strips) + 0.5) / strips * span
    dr = span / strips
    w = 2 * math.pi * freq if freq > 0 else 0.0
    t = np.arange(samples) / samples / (freq if freq > 0 else 1.0)
    phi = stroke * np.cos(w * t)[:, None]
    dphi = -stroke * w * np.sin(w * t)[:, None]
    wn = r[None, :] * dphi                       # each strip's speed along the wing's normal
    pitch = theta0 + theta1 * (r[None, :] / span) * np.sin(w * t + phase)[:, None]
    alpha = pitch - np.arctan2(wn, speed)
    alpha = (alpha + math.pi) % (2 * math.pi) - math.pi
    cl, cd = coefficients(p, alpha, np.sin(alpha), np.cos(alpha))
    v2 = speed ** 2 + wn ** 2
    v = np.sqrt(v2)
    ux, un = -speed / v, -wn / v                 # the stream, in (forward, normal)
    lx, ln = un, -ux                             # across it, toward the upper side
    q = 0.5 * rho * v2 * chord * dr
    fx, fn = q * (cl * lx + cd * ux), q * (cl * ln + cd * un)
    lift = float((fn * np.cos(phi)).sum(axis=1).mean())
    thrust = float(fx.sum(axis=1).mean())
    root_power = -(fn * r[None, :]).sum(axis=1) * dphi[:, 0]  # the servo's: against the air
    return lift, thrust, float(np.maximum(root_power, 0.0).mean())


def _minimize(cost, x0: list[float], seed: int) -> np.ndarray:
    """CMA-ES (patagia.search.cmaes), 40 generations of 12, from x0 (radians)."""
    x = np.array(x0)
    return minimize(CMAES(x, 0.15, 12, seed), cost, 40, cost(x))[0]


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--speed", type=float, default=22.0)
    ap.add_argument("--span", type=float, default=1.5)
    ap.add_argument("--chord", type=float, default=0.5)
    ap.add_argument("--freqs", type=float, nargs="+", default=[3.0, 4.0, 5.0])
    ap.add_argument("--strokes", type=float, nargs="+", default=[15.0, 25.0, 30.0],
                    help="Φ, degrees (half the stroke's peak to peak)")
    a = ap.parse_args()
    cfg = Config()
    p, rho = aero_params(cfg), cfg.aero.rho

    def fly(*args):
        return wing(p, rho, a.speed, a.span, a.chord, *args)

    glide = max((fly(0.0, 0.0, math.radians(x), 0.0, 0.0) + (math.radians(x),)
                 for x in np.arange(0.0, 15.0, 0.25)), key=lambda g: g[0] / -g[1])
    lift0, thrust0, _, theta_glide = glide
    ld = lift0 / -thrust0
    print(f"glide: L/D {ld:.2f} at {math.degrees(theta_glide):.1f}°, lift {lift0:.0f} N, "
          f"thrust {thrust0:.1f} N (speed {a.speed} m/s, span {a.span} m, chord {a.chord} m)")
    print("| Hz | Φ | St | stroke | lift N | thrust N | gain N | positive power W | "
          "gain·U / power |")
    print("|---|---|---|---|---|---|---|---|---|")
    for freq in a.freqs:
        for stroke_deg in a.strokes:
            stroke = math.radians(stroke_deg)
            st = freq * 2 * a.span * math.sin(stroke) / a.speed
            for kind in ("heave", "in phase", "quadrature"):
                def gait(x, kind=kind):
                    theta1 = 0.0 if kind == "heave" else x[1]
                    phase = math.pi / 2 if kind == "in phase" else x[2]
                    return x[0], theta1, phase

                def cost(x, stroke=stroke, freq=freq, gait=gait):
                    lift, thrust, _ = fly(stroke, freq, *gait(x))
                    return -(thrust + (lift - lift0) / ld) + 0.05 * max(0.0, lift0 - lift) ** 2

                best = min((_minimize(cost, [theta_glide, math.radians(10), ph], seed)
                            for seed, ph in enumerate((0.0, math.pi))), key=cost)
                lift, thrust, power = fly(stroke, freq, *gait(best))
                gain = thrust - thrust0 + (lift - lift0) / ld
                print(f"| {freq:g} | {stroke_deg:g}° | {st:.2f} | {kind} | {lift:.0f} | "
                      f"{thrust:.1f} | {gain:+.1f} | {power:.0f} | "
                      f"{gain * a.speed / power if power > 0 else 0.0:+.2f} |")


if __name__ == "__main__":
    main()
