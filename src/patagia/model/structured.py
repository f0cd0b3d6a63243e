"""The structured law: twelve parameters that set a few weights of the
paper's network (the rest stay zero), so that stage 2 starts from, and can
search among, controllers with a roll, a pitch and a yaw unit instead of the
zero network (docs/model.md, "Stage 2: the structured start"). The network is
the paper's (one hidden layer of H units, H from stage2.hidden_ratio); the law
needs H >= 5 and the gravity gyro (stage2.gyro = "gravity": inputs 6-8 are the
down direction g in body axes). Only these connections are set:

    hidden 0 (roll)  <- target y (a), g_y (b), dg_y/dt (q), its previous tail
                        twist output (e)                  -> tail twist (o1)
    hidden 1 (pitch) <- target z (c), g_x (d), dg_x/dt (q2), g_z (f)
                                                          -> tail bend (o2)
    hidden 2 (yaw)   <- target y (k)                      -> tail twist (o3)
    hidden 3, 4      <- g_y, g_x (weight 2) -> the phase outputs of the two
                        root ψ joints (weight 2): read back next step as
                        previous outputs, they are g one step ago, and the
                        rates above are differences of the two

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

N_PARAMS = 12
PARAM_NAMES = ("a", "b", "e", "o1", "c", "d", "f", "o2", "k", "o3", "q", "q2")
OUTPUT_SCALE = 0.1
RATE = 20.0  # 1 / control step: a difference of g over one step as a rate
MEMORY_GAIN = 2.0  # the memory units' weights in and out (bipolar sigmoid twice: about g)
MIN_HIDDEN = 5


def law_weights(params: np.ndarray, genome: Genome, layout: Layout) -> np.ndarray:
    """The full weight vector of the structured law with `params` (N_PARAMS
    values, in PARAM_NAMES order) for `genome`'s network `layout`."""
    p = np.asarray(params, dtype=np.float64)
    if p.shape != (N_PARAMS,):
        raise BrainError(f"the structured law has {N_PARAMS} parameters, got {p.size}")
    if layout.n_hidden < MIN_HIDDEN:
        raise BrainError(f"the structured law needs {MIN_HIDDEN} hidden units, the network "
                         f"has {layout.n_hidden} (raise stage2.hidden_ratio)")
    a, b, e, o1, c, d, f, o2, k, o3, q, q2 = p
    off = layout.offsets
    target, gyro, prev = off["in_target"], off["in_gyro"], off["in_previous"]
    names = genome.joint_names
    bend, twist = off["out_tail"], off["out_tail"] + 1
    # the phase output of each root ψ joint (outputs: scaling, phase per joint)
    mem_y = off["out_wing"] + 2 * names.index("L0_psi") + 1
    mem_x = off["out_wing"] + 2 * names.index("R0_psi") + 1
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
    return np.concatenate([w1.ravel(), w2.ravel()])


def start_params() -> np.ndarray:
    """The structured start: every parameter zero (the memory units alone)."""
    return np.zeros(N_PARAMS)
