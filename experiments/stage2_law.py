"""A structured start for stage 2 (issue 4): CMA-ES on twelve weights of the
network, the rest held at zero, then a brain file for `patagia simulate
--brain` and `patagia train --init`.

The network is the paper's layout (gyro = gravity, so inputs 6-8 are the down
direction g in body axes; H = 6 hidden neurons); only these connections are set:

    hidden 0 (roll)  <- target y, g_y, d(g_y)/dt, its previous aileron output
                     -> tip spar θ scaling, +left / -right   (ailerons)
    hidden 1 (pitch) <- target z, g_x, g_z, d(g_x)/dt  -> tail bend
    hidden 2 (yaw)   <- target y                       -> tail twist
    hidden 3, 4      <- g_y, g_x -> the phase outputs of the two root ψ joints,
                        whose held pose is zero (so the phase does nothing): read
                        back next step as previous outputs, they are g one step
                        ago, and the rates above are differences of the two.
                        On a creature that strokes its root ψ (a flapper) the
                        phase also warps that stroke, left and right unalike,
                        so the law is no longer odd in the lateral inputs
    hidden 5         <- bias -> cycle duration at its minimum, so the ailerons
                        (scalings, held for a cycle) change every 0.2 s

g_z feeds the pitch unit because it changes alike for a left and a right bank:
a banked turn needs more lift, so more pitch. The creature must hold its tip
spars off zero (examples/glider_aileron.json), or scaling them does nothing.
With `--roll tail` the roll unit twists the tail instead, every step, where a
scaling changes only once a cycle (a flapper's cycle is its wingbeat).
The search minimises `stage2.objective = "distance"` (mean distance to the
path minus 1000 x completion): eq. 12-13 with their group penalties put almost
every start in one flat group, on which the searches of RESULTS.md found nothing.

The hand-made glider's course brain (README, RESULTS.md), two searches; the
target 5 s ahead (`stage2.target_time`) instead of 1 s damps the weave:

    python experiments/stage2_law.py --out /tmp/law_left --path left --glide-ratio 5 \
        --generations 40 --set stage2.target_time=5
    python experiments/stage2_law.py --out /tmp/law_course --path course --glide-ratio 5 \
        --generations 40 --start /tmp/law_left/law.npy --sigma 0.3 --set stage2.target_time=5
"""

from __future__ import annotations

import argparse
import csv
import json
import time
from pathlib import Path

import numpy as np

N_PARAMS = 12
HIDDEN_RATIO = 0.14  # H = 6 for the glider's 16 wing DOFs (45 inputs)
OUTPUT_SCALE = 0.1  # a steady tail or aileron offset of a few degrees already turns hard
RATE = 20.0  # 1 / control step: a difference of g over one step as a rate
SPEED_PARAMS = 4  # --speed-unit: gain, set speed, tail spread and wing θ outputs
SPEED_GAIN = 10.0  # gain 1: 5 m/s over the set speed is 1 at the speed unit's input
SPEED_SET = 30.0  # set speed at its parameter 0, m/s (10 m/s a unit)


def law_weights(p: np.ndarray, layout, names: list[str], segment: int,
                keep_cycle: bool = False, roll: str = "aileron", collective: bool = False,
                speed_unit: bool = False, velocity_scale: float = 0.0,
                velocity: bool = False) -> np.ndarray:
    """The full weight vector of the structured law with parameters `p`
    (`keep_cycle`: leave the creature's own cycle duration, for a flapper;
    `roll = "tail"`: the roll unit twists the tail instead of scaling the
    aileron segments, so it acts every step rather than once a cycle;
    `collective`, `speed_unit`, `velocity`: the extra weights of --collective,
    --speed-unit and --velocity, in that order after the twelve; `velocity_scale`:
    stage2.velocity_scale, which the speed unit's set speed needs)."""
    a, b, e, o1, c, d, f, o2, k, o3, q, q2 = p[:N_PARAMS]
    extra = list(p[N_PARAMS:])
    col = extra.pop(0) if collective else 0.0
    if speed_unit:
        if not keep_cycle:
            raise ValueError("the speed unit is hidden neuron 5, the cycle unit's: "
                             "it needs keep_cycle")
        gain, set_speed, o_spread, o_wing = extra[:SPEED_PARAMS]
        extra = extra[SPEED_PARAMS:]
    v_roll, v_pitch = extra[:2] if velocity else (0.0, 0.0)
    nu = layout.n_dofs
    jl, jr = names.index(f"L{segment}_theta"), names.index(f"R{segment}_theta")
    reg_y, reg_x = 2 * names.index("L0_psi") + 1, 2 * names.index("R0_psi") + 1  # phases
    w1 = np.zeros((layout.n_hidden, layout.n_in))
    w2 = np.zeros((layout.n_out, layout.n_hidden))
    prev = 9  # the previous outputs start at input 9
    roll_out = 2 * nu + 1 if roll == "tail" else 2 * jl  # what the roll unit moves
    w1[0, 1], w1[0, 7], w1[0, prev + roll_out] = a, b + q * RATE, e
    w1[0, prev + reg_y] = -q * RATE
    w1[1, 2], w1[1, 6], w1[1, 8] = c, d + q2 * RATE, f
    w1[1, prev + reg_x] = -q2 * RATE
    w1[0, 4], w1[1, 5] = v_roll, v_pitch  # --velocity: the velocity's body y and z
    w1[2, 1] = k
    w1[3, 7], w1[4, 6] = 2.0, 2.0   # bipolar sigmoid twice, x2 each: about g itself
    w1[5, layout.n_in - 1] = 10.0   # bias
    if roll == "tail":
        w2[2 * nu + 1, 0] = o1 * OUTPUT_SCALE
    else:
        w2[2 * jl, 0], w2[2 * jr, 0] = o1 * OUTPUT_SCALE, -o1 * OUTPUT_SCALE
    # the pitch unit on both sides alike: more (or less) of the segment's pose and beat
    w2[2 * jl, 1] = w2[2 * jr, 1] = col * OUTPUT_SCALE
    w2[2 * nu, 1] = o2 * OUTPUT_SCALE        # tail bend
    w2[2 * nu + 1, 2] = o3 * OUTPUT_SCALE    # tail twist
    w2[reg_y, 3], w2[reg_x, 4] = 2.0, 2.0
    if not keep_cycle:
        w2[2 * nu + 3, 5] = -10.0            # cycle duration: its minimum
    elif speed_unit:  # hidden 5 <- speed along the body above a set speed
        v_scale = SPEED_GAIN * gain
        w1[5, 3] = v_scale
        w1[5, layout.n_in - 1] = -v_scale * velocity_scale * (SPEED_SET + 10.0 * set_speed)
        w2[2 * nu + 2, 5] = o_spread         # -> tail spread (tail area: lift and drag)
        for side in "LR":                    # -> every segment's θ scaling, both sides
            for j, name in enumerate(names):
                if name.startswith(side) and name.endswith("_theta"):
                    w2[2 * j, 5] += o_wing * OUTPUT_SCALE
    return np.concatenate([w1.ravel(), w2.ravel()])


def tail_motion(flights: list, per_candidate: int) -> np.ndarray:
    """Each candidate's mean tail motion a control step, degrees of bend + twist,
    over its flights (in the trainer's order: candidate by candidate)."""
    motion = []
    for r in flights:
        pose = np.degrees(np.asarray(r.recording["tail_pose"])[1:, :2])
        motion.append(float(np.abs(np.diff(pose, axis=0)).sum(axis=1).mean())
                      if len(pose) > 1 else 0.0)
    return np.asarray(motion).reshape(-1, per_candidate).mean(axis=1)


def main() -> None:
    import cma

    from patagia.model.brain import Brain
    from patagia.model.config import Config
    from patagia.model.paths import generation_paths, parse_paths_spec, resolve
    from patagia.runs import load_creature_genome
    from patagia.sim.evaluate import Evaluation, PathEvaluator
    from patagia.stages.stage2 import objective as stage2_objective

    ap = argparse.ArgumentParser()
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--creature", default="examples/glider_aileron.json")
    ap.add_argument("--path", nargs="+", default=["left"],
                    help="training paths (built-in names or files; with several, the "
                    "objective is their mean), or random:K for K fresh random paths a "
                    "generation, as `patagia train --paths random:K`")
    ap.add_argument("--glide-ratio", type=float, default=6.0)
    ap.add_argument("--speed", type=float, default=27.0, help="start speed, m/s")
    ap.add_argument("--speeds", type=float, nargs="+", metavar="V",
                    help="fly every candidate from each of these start speeds (m/s) and "
                    "score the mean, so the law does not hang on one start (default: "
                    "--speed alone); the brain file's config keeps --speed")
    ap.add_argument("--cruise", type=float, default=26.0,
                    help="speed that sets the default flight length, m/s")
    ap.add_argument("--steps", type=int, help="flight steps at most (default: the path's "
                    "length at --cruise; a flight ends at its path's end)")
    ap.add_argument("--aileron-segment", type=int, default=1)
    ap.add_argument("--roll", choices=("aileron", "tail"), default="aileron",
                    help="what the roll unit moves: the aileron segments' θ scalings "
                    "(held a cycle) or the tail twist (set every step)")
    ap.add_argument("--collective", action="store_true",
                    help="a 13th weight: the pitch unit also scales the aileron segment's "
                    "θ alike on both sides (lift and thrust in a banked turn)")
    ap.add_argument("--speed-unit", action="store_true",
                    help="four more weights, with --keep-cycle (the cycle unit is then "
                    "free): hidden 5 reads the speed along the body above a set speed and "
                    "sets the tail spread and every segment's θ scaling (a brake, or more "
                    "lift, where a path descends steeper than the creature glides)")
    ap.add_argument("--velocity", action="store_true",
                    help="two more weights: the velocity's body y into the roll unit and "
                    "its body z into the pitch unit (with the target's, the angle between "
                    "where the creature flies and where the target is)")
    ap.add_argument("--keep-cycle", action="store_true",
                    help="keep the creature's own cycle duration (a flapping creature: the "
                    "0.2 s minimum would triple its wingbeat); its scalings then change "
                    "once a wingbeat")
    ap.add_argument("--generations", type=int, default=30)
    ap.add_argument("--popsize", type=int, default=16)
    ap.add_argument("--sigma", type=float, default=1.0)
    ap.add_argument("--start", type=Path, help="parameters to start from (law.npy)")
    ap.add_argument("--extra-sigma", type=float, metavar="S",
                    help="the start spread of the weights --start lacks (--collective, "
                    "--speed-unit, --velocity), where --sigma is small for those it has")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--smooth", type=float, default=0.0, metavar="W",
                    help="add W x the tail's mean motion a step (degrees of bend and "
                    "twist) to the objective: the tail pose is set directly, at no cost, "
                    "so without this a search may let it chatter")
    ap.add_argument("--set", action="append", default=[], metavar="K=V",
                    help="further config overrides, as for patagia")
    a = ap.parse_args()

    cfg = Config()
    for key, value in (("stage2.gyro", "gravity"), ("stage2.hidden_ratio", HIDDEN_RATIO),
                       ("sim.speed", a.speed), ("stage2.path_glide_ratio", a.glide_ratio),
                       ("stage2.objective", "distance")):
        cfg.set(key, value)
    cfg.apply_overrides(a.set)
    genome = load_creature_genome(a.creature, cfg)
    trainers = []  # one a start speed; each flies the same creature
    for v in a.speeds or [cfg.sim.speed]:
        at = Config.from_dict(cfg.to_dict())
        at.set("sim.speed", v)
        trainers.append(PathEvaluator(at, genome, a.workers))
    names = trainers[0].creature.joint_names  # the trainers have developed it already
    layout = trainers[0].layout
    if layout.n_hidden < 6:
        raise SystemExit(f"the law needs 6 hidden neurons, this creature's layout has "
                         f"{layout.n_hidden}")
    random_spec = a.path[0] if a.path[0].startswith("random:") else None
    if any(p.startswith("random:") for p in a.path) and len(a.path) > 1:
        raise SystemExit("--path random:K trains on random paths alone")
    if random_spec:
        parse_paths_spec(random_spec)
    glide = cfg.stage2.path_glide_ratio  # --glide-ratio, or a --set of it

    def training_paths(gen: int) -> list:
        if random_spec:  # the trainer's own draw, so the held-out seeds stay unseen
            return generation_paths(random_spec, cfg, a.seed, gen)
        return [resolve(p, glide) for p in a.path]

    def flight_steps(paths: list) -> int:
        return a.steps or int(max(p.length for p in paths) / a.cruise / cfg.sim.control_dt)

    if a.speed_unit and not a.keep_cycle:
        raise SystemExit("--speed-unit needs --keep-cycle (hidden 5 is otherwise the "
                         "cycle unit)")
    n_params = (N_PARAMS + (1 if a.collective else 0) + (SPEED_PARAMS if a.speed_unit else 0)
                + (2 if a.velocity else 0))
    x0 = np.zeros(n_params)
    have = 0  # how many of the weights the start gives
    if a.start:  # a start without the extra weights gets them at zero
        start = np.load(a.start)
        have = min(n_params, len(start))
        x0[:have] = start[:have]
    options = {"popsize": a.popsize, "seed": a.seed, "verbose": -9}
    if a.extra_sigma is not None:
        options["CMA_stds"] = [1.0] * have + [a.extra_sigma / a.sigma] * (n_params - have)
    es = cma.CMAEvolutionStrategy(x0, a.sigma, options)
    a.out.mkdir(parents=True, exist_ok=True)
    best = (np.inf, x0, 0.0, 0.0)
    rows = []
    t0 = time.time()
    for gen in range(a.generations):
        xs = es.ask()
        paths = training_paths(gen)
        steps = flight_steps(paths)
        weights = [law_weights(x, layout, names, a.aileron_segment, a.keep_cycle, a.roll,
                               a.collective, a.speed_unit, cfg.stage2.velocity_scale,
                               a.velocity)
                   for x in xs]
        objectives, evs = [], []
        for tr in trainers:
            ev, flights = tr.evaluate(weights, paths, check_time=steps * cfg.sim.control_dt,
                                      steps=steps, record=a.smooth > 0)
            objective = stage2_objective(ev, cfg.stage2)
            if a.smooth > 0:
                objective = objective + a.smooth * tail_motion(flights, len(paths))
            objectives.append(objective)
            evs.append(ev)
        objective = np.mean(objectives, axis=0)
        ev = Evaluation.mean(evs)
        es.tell(xs, list(objective))
        i = int(np.argmin(objective))
        if objective[i] < best[0]:
            best = (float(objective[i]), np.asarray(xs[i]), float(ev.completion[i]),
                    float(ev.mean_distance[i]))
        rows.append({"generation": gen, "objective": float(objective[i]),
                     "completion": float(ev.completion[i]),
                     "mean_distance": float(ev.mean_distance[i]), "group": ev.groups[i],
                     "seconds": round(time.time() - t0, 1)})
        print(json.dumps(rows[-1]), flush=True)
    if random_spec:  # each generation flew other paths: the search's mean, not a lucky draw
        best = (np.nan, np.asarray(es.result.xfavorite), np.nan, np.nan)
    np.save(a.out / "law.npy", best[1])
    w = law_weights(best[1], layout, names, a.aileron_segment, a.keep_cycle, a.roll,
                    a.collective, a.speed_unit, cfg.stage2.velocity_scale, a.velocity)
    Brain(genome, layout, w).save(a.out / "law.json")
    # the config the search flew: a stage-1 run folder's own config.toml (a start
    # roll, say) is not what it flew, so `simulate RUN` needs this one as --config
    cfg.save(a.out / "config.toml")
    with open(a.out / "log.csv", "w", newline="") as f:
        wr = csv.DictWriter(f, fieldnames=list(rows[0]))
        wr.writeheader()
        wr.writerows(rows)
    what = "the search's mean (random paths)" if random_spec else \
        f"best: completion {best[2]:.3f}, mean distance {best[3]:.1f} m"
    print(f"{what}, {time.time() - t0:.0f} s -> {a.out / 'law.json'}")
    fly_path = "course" if random_spec else a.path[0]
    if random_spec:
        steps = flight_steps([resolve(fly_path, glide)])
    print(f"fly it: patagia simulate {a.creature} --brain {a.out / 'law.json'} --config "
          f"{a.out / 'config.toml'} --path {fly_path} --seconds {steps * cfg.sim.control_dt:g} "
          "--json")


if __name__ == "__main__":
    main()
