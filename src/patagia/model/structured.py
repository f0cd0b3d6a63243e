"""The structured law: thirteen parameters that set a few weights of the
paper's network (the rest stay zero), so that stage 2 starts from, and can
search among, controllers with a roll, a pitch and a yaw unit instead of the
zero network (docs/model.md, "Stage 2: the structured start"). The network is
the paper's (one hidden layer of H units, H from stage2.hidden_ratio); the law
needs H >= 6 and the gravity gyro (stage2.gyro = "gravity": inputs 6-8 are the
down direction g in body axes). Only these connections are set:

    hidden 0 (roll)  <- target y (a), its rate (r), g_y (b), dg_y/dt (q), its
                        previous tail twist output (e)    -> tail twist (o1)
    hidden 1 (pitch) <- target z (c), g_x (d), dg_x/dt (q2), g_z (f)
                                                          -> tail bend (o2)
    hidden 2 (yaw)   <- target y (k)                      -> tail twist (o3)
    hidden 3, 4      <- g_y, g_x (weight 2) -> the phase outputs of the two
                        root ψ joints (weight 2): read back next step as
                        previous outputs, they are g one step ago, and the
                        rates above are differences of the two
    hidden 5         <- target y (weight 2·BEARING_MEMORY) -> the phase output
                        of the left root θ joint (weight 2): target y one step
                        ago, times BEARING_MEMORY; the roll unit's bearing
                        rate (r) is the difference (set only when r ≠ 0)

The bearing rate damps the guidance loop. Steering on the bearing alone (a,
k) is a proportional law on a target that lies seconds ahead; through the
lag of a bank, a creature that rolls slowly weaves about the path in a
lightly damped oscillation (the slow creature: ±20 m at a period of about
10 s). The rate of the bearing leads it by a quarter period (docs/model.md,
"Stage 2: the structured start"). Its memory is small (BEARING_MEMORY) so that
the two bipolar sigmoids pass it almost linearly and the θ phase it borrows
moves little. A law of the first 12 parameters (brains trained before the
bearing rate) is the law with r = 0, weight for weight.

g_z feeds the pitch unit because it changes alike for a left and a right bank:
a banked turn needs more lift, so more pitch. The output gains are scaled by
OUTPUT_SCALE (a steady tail offset of a few degrees already turns hard). All
parameters at zero is the structured start: the memory units alone, the tail
held (on a creature that strokes its root ψ, the phase outputs also warp that
stroke a little). Plain data: no MuJoCo."""

from __future__ import annotations

import numpy as np

from .brain import BrainError, Layout
from .genome import Genome

N_PARAMS = 13
PARAM_NAMES = ("a", "b", "e", "o1", "c", "d", "f", "o2", "k", "o3", "q", "q2", "r")
N_PARAMS_BEFORE_RATE = 12  # the law before the bearing rate r (brains until 2026-12-18)
OUTPUT_SCALE = 0.1
RATE = 20.0  # 1 / control step: a difference of g over one step as a rate
MEMORY_GAIN = 2.0  # the memory units' weights in and out (bipolar sigmoid twice: about g)
BEARING_MEMORY = 0.05  # the bearing memory holds target y times this (to 0.7% at |y| <= 2)
MIN_HIDDEN = 6


def law_weights(params: np.ndarray, genome: Genome, layout: Layout) -> np.ndarray:
    """The full weight vector of the structured law with `params` (N_PARAMS
    values, in PARAM_NAMES order, or the first N_PARAMS_BEFORE_RATE: r = 0)
    for `genome`'s network `layout`."""
    p = full_params(params)
    if layout.n_hidden < MIN_HIDDEN:
        raise BrainError(f"the structured law needs {MIN_HIDDEN} hidden units, the network "
                         f"has {layout.n_hidden} (raise stage2.hidden_ratio)")
    a, b, e, o1, c, d, f, o2, k, o3, q, q2, r = p
    off = layout.offsets
    target, gyro, prev = off["in_target"], off["in_gyro"], off["in_previous"]
    names = genome.joint_names
    bend, twist = off["out_tail"], off["out_tail"] + 1

    def phase_output(joint: str) -> int:  # the wing outputs: scaling, phase per joint
        return off["out_wing"] + 2 * names.index(joint) + 1

    mem_y, mem_x = phase_output("L0_psi"), phase_output("R0_psi")  # the root ψ joints'
    w1 = np.zeros((layout.n_hidden, layout.n_in))
    w2 = np.zeros((layout.n_out, layout.n_hidden))
    w1[0, target + 1], w1[0, gyro + 1] = a, b + q * RATE
    w1[0, prev + twist], w1[0, prev + mem_y] = e, -q * RATE
    w1[1, target + 2], w1[1, gyro + 0], w1[1, gyro + 2] = c, d + q2 * RATE, f
    w1[1, prev + mem_x] = -q2 * RATE
    w1[2, target + 1] = k
    w1[3, gyro + 1] = w1[4, gyro + 0] = MEMORY_GAIN
    w2[twist, 0] = o1 * OUTPUT_SCALE
    w2[bend, 1] = o2 * OUTPUT_SCALE
    w2[twist, 2] = o3 * OUTPUT_SCALE
    w2[mem_y, 3] = w2[mem_x, 4] = MEMORY_GAIN
    if r != 0.0:  # the bearing rate, from the bearing one step ago (hidden 5)
        mem_t = phase_output("L0_theta")
        w1[5, target + 1] = MEMORY_GAIN * BEARING_MEMORY
        w2[mem_t, 5] = MEMORY_GAIN
        w1[0, target + 1] += r * RATE
        w1[0, prev + mem_t] = -r * RATE / BEARING_MEMORY
    return np.concatenate([w1.ravel(), w2.ravel()])


def full_params(params: np.ndarray) -> np.ndarray:
    """`params` as the N_PARAMS of today's law: a law of N_PARAMS_BEFORE_RATE
    values (a brain trained before the bearing rate) gets r = 0."""
    p = np.asarray(params, dtype=np.float64)
    if p.shape == (N_PARAMS_BEFORE_RATE,):
        p = np.append(p, 0.0)
    if p.shape != (N_PARAMS,):
        raise BrainError(f"the structured law has {N_PARAMS} parameters "
                         f"({N_PARAMS_BEFORE_RATE} before the bearing rate), got {p.size}")
    return p


def start_params() -> np.ndarray:
    """The structured start: every parameter zero (the memory units alone)."""
    return np.zeros(N_PARAMS)
