"""The stage-2 network (DESIGN.md §2.6): layout and weight count H·(4N+17),
the C++ forward pass against numpy, the inputs the episode loop feeds it, the
time warp of the phase output, and brain files."""

from __future__ import annotations

import json
import math

import mujoco
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from patagia import _core
from patagia.model.brain import Brain, BrainError, Layout
from patagia.model.config import Config
from patagia.model.genome import random_genome
from patagia.model.paths import builtin
from patagia.sim.develop import develop
from patagia.sim.episode import core_brain, core_path, episode_settings, fly


def genome(seed: int, segments: int = 4):
    return random_genome(np.random.default_rng(seed), Config().genome, segments=segments)


def bipolar(x: np.ndarray) -> np.ndarray:
    return 2.0 / (1.0 + np.exp(-x)) - 1.0


def numpy_forward(layout: Layout, weights: np.ndarray, inputs: np.ndarray) -> np.ndarray:
    """Independent forward pass: weights are w1 (H, n_in) row-major, then w2 (n_out, H)."""
    h, n_in, n_out = layout.n_hidden, layout.n_in, layout.n_out
    w1 = weights[:h * n_in].reshape(h, n_in)
    w2 = weights[h * n_in:].reshape(n_out, h)
    return bipolar(w2 @ bipolar(w1 @ inputs))


# ----------------------------------------------------------------- layout
@pytest.mark.parametrize("segments", [4, 5, 7, 10])
@pytest.mark.parametrize("ratio", [0.5, 1.0, 1.5, 2.0])
def test_layout_weight_count_is_h_times_4n_plus_17(segments, ratio):
    g = genome(segments, segments)
    n = g.n_dofs
    assert n == 4 * segments  # θ and ψ per segment, both wings
    lay = Layout.for_genome(g, ratio)
    assert lay.n_dofs == n
    # inputs: target 3, velocity 3, gyro 3, previous outputs except D (2N + 3), bias
    assert lay.n_in == 3 + 3 + 3 + (2 * n + 3) + 1 == 2 * n + 13
    # outputs: s and p per DOF, three tail DOFs, the cycle duration D
    assert lay.n_out == 2 * n + 3 + 1 == 2 * n + 4
    assert lay.n_hidden == max(1, round(ratio * lay.n_in))
    assert lay.n_weights == lay.n_hidden * (4 * n + 17)
    assert lay.n_weights == lay.n_hidden * lay.n_in + lay.n_out * lay.n_hidden
    w1, w2 = lay.split(np.arange(lay.n_weights, dtype=float))
    assert w1.shape == (lay.n_hidden, lay.n_in) and w2.shape == (lay.n_out, lay.n_hidden)
    assert w1[0, 0] == 0 and w2[-1, -1] == lay.n_weights - 1
    core = core_brain(lay, np.zeros(lay.n_weights))
    assert (core.n_in, core.n_hidden, core.n_out) == (lay.n_in, lay.n_hidden, lay.n_out)


def test_layout_refuses_a_wrong_weight_count():
    lay = Layout(n_dofs=16, n_hidden=3)
    for n in (0, lay.n_weights - 1, lay.n_weights + 1):
        with pytest.raises(BrainError, match=f"{n} values, expected {lay.n_weights}"):
            lay.split(np.zeros(n))


# ---------------------------------------------------------------- forward
@pytest.mark.parametrize("n_dofs,n_hidden", [(16, 1), (16, 45), (24, 30), (40, 93)])
def test_core_forward_equals_numpy(n_dofs, n_hidden):
    lay = Layout(n_dofs=n_dofs, n_hidden=n_hidden)
    rng = np.random.default_rng(n_dofs * 100 + n_hidden)
    for _ in range(5):
        w = rng.normal(0.0, 0.5, lay.n_weights)
        x = rng.normal(0.0, 1.0, lay.n_in)
        out = core_brain(lay, w).forward(x)
        assert out.shape == (lay.n_out,)
        np.testing.assert_allclose(out, numpy_forward(lay, w, x), rtol=0, atol=1e-14)


def test_forward_zero_weights_give_zero_and_no_output_bias():
    lay = Layout(n_dofs=16, n_hidden=20)
    rng = np.random.default_rng(1)
    x = rng.normal(0.0, 1.0, lay.n_in)
    assert np.all(core_brain(lay, np.zeros(lay.n_weights)).forward(x) == 0.0)
    # no bias anywhere but the inputs: zero inputs give exactly zero whatever the weights
    w = rng.normal(0.0, 3.0, lay.n_weights)
    assert np.all(core_brain(lay, w).forward(np.zeros(lay.n_in)) == 0.0)
    # bipolar sigmoid: odd, bounded by 1
    net = core_brain(lay, w)
    np.testing.assert_allclose(net.forward(-x), -net.forward(x), atol=1e-15)
    big = core_brain(lay, w * 100).forward(x)
    assert np.all(np.abs(big) <= 1.0)


def test_core_brain_refuses_bad_sizes():
    with pytest.raises(ValueError):
        _core.Brain(3, 2, 2, np.zeros(5), np.zeros(4))
    with pytest.raises(ValueError):
        _core.Brain(0, 2, 2, np.zeros(0), np.zeros(4))
    b = _core.Brain(3, 2, 2, np.zeros(6), np.zeros(4))
    with pytest.raises(ValueError):
        b.forward(np.zeros(4))


@pytest.mark.parametrize("gyro", ["rate", "gravity"])
def test_episode_feeds_the_network_its_documented_inputs(gyro):
    """Rebuild each step's inputs from the recording (target and velocity in body axes,
    the gyro: body angular velocity or the down direction in body axes, previous
    outputs except D, bias last) and check the recorded outputs are the forward
    pass of them."""
    cfg = Config()
    cfg.stage2.gyro = gyro
    g = genome(3)
    c = develop(g, cfg)
    lay = Layout.for_genome(g, 0.5)
    w = np.random.default_rng(0).normal(0.0, 0.3, lay.n_weights)
    s = episode_settings(cfg, steps=40, record=True)
    r = fly([c], s, 1, [core_brain(lay, w)], [core_path(builtin("left"), cfg)])[0]
    assert r.end_reason == "timeout"
    rec = r.recording
    assert rec["outputs"].shape == (41, lay.n_out)
    assert np.all(rec["outputs"][0] == 0.0)
    assert np.abs(rec["outputs"][1:]).max() > 0.05  # the test means something
    m, d, b = c.model, mujoco.MjData(c.model), c.fuselage_body
    for k in range(40):
        d.qpos[:], d.qvel[:] = rec["qpos"][k], rec["qvel"][k]
        mujoco.mj_forward(m, d)
        rot, x = d.xmat[b].reshape(3, 3), d.xipos[b]
        v = d.cvel[b, 3:] + np.cross(d.cvel[b, :3], x - d.subtree_com[m.body_rootid[b]])
        inputs = np.concatenate([
            rot.T @ (rec["path_target"][k] - x) * s.position_scale,
            rot.T @ v * s.velocity_scale,
            rot.T @ (d.cvel[b, :3] if gyro == "rate" else [0.0, 0.0, -1.0]) * s.gyro_scale,
            rec["outputs"][k][:-1],
            [1.0],
        ])
        assert inputs.shape == (lay.n_in,)
        np.testing.assert_allclose(rec["outputs"][k + 1], numpy_forward(lay, w, inputs),
                                   rtol=0, atol=1e-12, err_msg=f"step {k}")


# -------------------------------------------------------------- time warp
@settings(max_examples=200, deadline=None)
@given(p=st.floats(-0.999, 0.999), cycle=st.floats(0.2, 0.6),
       a=st.floats(0.0, 1.0), b=st.floats(0.0, 1.0))
def test_time_warp_is_monotone_for_phase_below_one(p, cycle, a, b):
    lo, hi = sorted((a * cycle, b * cycle))
    assert _core.time_warp(lo, p, cycle) <= _core.time_warp(hi, p, cycle) + 1e-15


@pytest.mark.parametrize("p", [-0.99, -0.5, 0.0, 0.3, 0.99])
@pytest.mark.parametrize("cycle", [0.2, 0.37, 0.6])
def test_time_warp_maps_one_cycle_onto_itself(p, cycle):
    tau = np.linspace(0.0, cycle, 2001)
    warped = np.array([_core.time_warp(t, p, cycle) for t in tau])
    assert warped[0] == 0.0
    assert warped[-1] == pytest.approx(cycle, abs=1e-15)
    assert np.all(np.diff(warped) > 0.0)  # strictly increasing: onto, one to one
    assert np.all((warped[:-1] >= 0.0) & (warped[:-1] < cycle))
    # the formula t' = t + (p·D/2π)·sin(2πt/D); p = 0 is the identity
    np.testing.assert_allclose(warped, tau + p * cycle / (2 * math.pi) *
                               np.sin(2 * math.pi * tau / cycle), rtol=0, atol=1e-15)
    if p == 0.0:
        assert np.array_equal(warped, tau)


def test_time_warp_is_not_monotone_beyond_one():
    # |p| > 1 folds the cycle back: the bound in the design is the real one
    tau = np.linspace(0.0, 0.4, 401)
    warped = np.array([_core.time_warp(t, 1.5, 0.4) for t in tau])
    assert np.any(np.diff(warped) < 0.0)


# -------------------------------------------------------------- brain files
def test_brain_json_round_trip(tmp_path):
    g = genome(5)
    lay = Layout.for_genome(g, 1.0)
    w = np.random.default_rng(2).normal(0.0, 1.0, lay.n_weights)
    Brain(g, lay, w).save(tmp_path / "b.json")
    back = Brain.load(tmp_path / "b.json")
    assert back.layout == lay
    assert np.array_equal(back.weights, w)
    assert back.genome.to_dict() == g.to_dict()
    assert not (tmp_path / "b.json.tmp").exists()


def _brain_dict() -> dict:
    g = genome(5)
    lay = Layout(n_dofs=g.n_dofs, n_hidden=2)
    return Brain(g, lay, np.zeros(lay.n_weights)).to_dict()


@pytest.mark.parametrize("change,message", [
    (lambda d: d.update(format="patagia.genome"), "format must be"),
    (lambda d: d.update(version=2), "version must be"),
    (lambda d: d.update(n_dofs=12), "does not match its genome"),
    (lambda d: d.update(n_hidden=0), "n_hidden"),
    (lambda d: d.update(n_hidden=True), "n_hidden"),
    (lambda d: d["weights"].pop(), "expected 162"),
    (lambda d: d["weights"].__setitem__(0, "x"), "list of numbers"),
    (lambda d: d["weights"].__setitem__(0, float("nan")), "finite"),
    (lambda d: d["genome"].__setitem__("body_length", 99.0), "brain.genome"),
])
def test_bad_brain_files_are_refused_in_one_line(tmp_path, change, message):
    d = _brain_dict()
    change(d)
    f = tmp_path / "bad.json"
    f.write_text(json.dumps(d))
    with pytest.raises(BrainError, match=message) as e:
        Brain.load(f)
    assert "\n" not in str(e.value) and str(f) in str(e.value)


def test_unreadable_brain_files_are_refused(tmp_path):
    with pytest.raises(BrainError, match="cannot read brain"):
        Brain.load(tmp_path / "missing.json")
    (tmp_path / "b.json").write_text("{not json")
    with pytest.raises(BrainError, match="not valid JSON"):
        Brain.load(tmp_path / "b.json")
    (tmp_path / "c.json").write_text("[1, 2]")
    with pytest.raises(BrainError, match="expected a JSON object"):
        Brain.load(tmp_path / "c.json")
