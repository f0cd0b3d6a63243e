"""The C++ boundary: bound settings with no numbers of their own (Table 1 lives
in config.py), Results that are the core's struct with names from the core,
plain-data transport, one CreatureSpec, the network layout handed to C++."""

from __future__ import annotations

import math
import pickle
import types

import numpy as np
import pytest

from patagia import _core
from patagia.model.brain import Layout
from patagia.model.config import Config
from patagia.model.genome import random_genome
from patagia.model.paths import builtin
from patagia.sim.develop import develop
from patagia.sim.episode import (
    END_REASONS,
    FIELDS,
    GROUPS,
    Result,
    aero_params,
    core_brain,
    core_path,
    episode_settings,
    fly,
    unset_fields,
)


@pytest.fixture(scope="module")
def creature():
    cfg = Config()
    return develop(random_genome(np.random.default_rng(5), cfg.genome, segments=4), cfg)


def _fields(obj) -> dict:
    return {k: getattr(obj, k) for k, v in vars(type(obj)).items() if isinstance(v, property)}


def test_core_settings_carry_no_numbers_of_their_own():
    for bare in (_core.EpisodeSettings(), _core.AeroParams()):
        for name, value in _fields(bare).items():
            if isinstance(value, float):
                assert math.isnan(value), name
            elif isinstance(value, bool):
                assert value is False, name
            elif isinstance(value, int):
                assert value == 0, name
    assert set(unset_fields(_core.EpisodeSettings())) >= {"ka", "k1", "control_dt", "speed"}


def test_config_sets_every_field():
    cfg = Config()
    s = episode_settings(cfg)
    assert unset_fields(s) == [] and unset_fields(s.aero) == []
    assert unset_fields(aero_params(cfg)) == []
    assert (s.ka, s.k2, s.aero.rho) == (cfg.fitness.ka, cfg.stage2.k2, cfg.aero.rho)
    assert (s.cull_step, s.cull_threshold, s.check_time) == (-1, -math.inf, 0.0)


def test_names_come_from_the_core_enums():
    assert END_REASONS == tuple(e.name for e in _core.EndReason) == \
        ("timeout", "ground", "blowup", "culled", "path_end")
    assert GROUPS == tuple(g.name for g in _core.Group) == \
        ("survivor", "heading_failure", "blowup")
    assert [e.value for e in _core.EndReason] == list(range(len(END_REASONS)))


def test_a_result_built_in_python():
    r = Result(fitness=1.5, end_reason="blowup", final_position=[0, 0, 1000], steps=3,
               error="development failed")
    assert (r.fitness, r.end_reason, r.group, r.steps) == (1.5, "blowup", "survivor", 3)
    assert r.final_position == [0.0, 0.0, 1000.0] and r.recording is None
    assert r.metrics()["final_position"] == [0.0, 0.0, 1000.0]
    r.end_reason, r.group = "culled", "heading_failure"
    assert (r.end_reason, r.group) == ("culled", "heading_failure")
    with pytest.raises(ValueError, match="timeout"):
        r.end_reason = "crashed"
    with pytest.raises(TypeError, match="no field"):
        Result(fitnes=1.0)


def _plain(x) -> bool:
    if isinstance(x, dict):
        return all(isinstance(k, str) and _plain(v) for k, v in x.items())
    if isinstance(x, list):
        return all(_plain(v) for v in x)
    return x is None or isinstance(x, float | int | str | bool | np.ndarray)


def test_results_cross_process_boundaries_as_plain_data(creature):
    cfg = creature.config
    lay = Layout.for_genome(creature.genome, 0.3)
    w = np.random.default_rng(1).normal(0.0, 0.3, lay.n_weights)
    s = episode_settings(cfg, steps=30, record=True)
    for r in fly([creature], s) + fly([creature], s, 1, [core_brain(lay, w)],
                                      [core_path(builtin("left"), cfg)]):
        d = r.to_dict()
        assert set(FIELDS) == set(r.metrics()) | set(r.path_metrics()) | {"error", "recording"}
        assert tuple(d) == FIELDS and _plain(d)
        assert pickle.loads(pickle.dumps(d)).keys() == d.keys()
        for back in (Result.from_dict(d), pickle.loads(pickle.dumps(r))):
            assert type(back) is Result
            assert back.metrics() == r.metrics() and back.path_metrics() == r.path_metrics()
            assert back.error == r.error
            assert back.recording.keys() == r.recording.keys()
            for k in r.recording:
                np.testing.assert_array_equal(back.recording[k], r.recording[k])
    assert "outputs" in r.recording and r.recording["outputs"].shape == (31, lay.n_out)


def test_recording_arrays_outlive_their_result(creature):
    r = fly([creature], episode_settings(creature.config, steps=10, record=True))[0]
    rec = r.recording
    assert rec is r.recording  # one dict per Result
    qpos = rec["qpos"].copy()
    del r, rec
    again = fly([creature], episode_settings(creature.config, steps=10, record=True))[0]
    np.testing.assert_array_equal(again.recording["qpos"], qpos)


def test_one_creature_spec_builds_the_same_creature(creature):
    s = episode_settings(creature.config, steps=60)
    twin = types.SimpleNamespace(core=_core.Creature(creature.model, creature.spec))
    a, b = fly([creature, twin], s)
    assert a.to_dict() == b.to_dict()
    spec, kv = creature.spec, creature.spec.act_kv
    spec.act_kv = kv[:-1]
    try:
        with pytest.raises(ValueError, match="one entry per actuator"):
            _core.Creature(creature.model, spec)
    finally:
        spec.act_kv = kv


def test_a_brain_without_its_layout_is_an_error_result(creature):
    cfg = creature.config
    lay = Layout.for_genome(creature.genome, 0.3)
    w1, w2 = lay.split(np.zeros(lay.n_weights))
    bare = _core.Brain(lay.n_in, lay.n_hidden, lay.n_out, np.ascontiguousarray(w1),
                       np.ascontiguousarray(w2))
    other = Layout(n_dofs=lay.n_dofs - 4, n_hidden=2)
    for brain in (bare, core_brain(other, np.zeros(other.n_weights))):
        r = fly([creature], episode_settings(cfg, steps=5), 1, [brain],
                [core_path(builtin("left"), cfg)])[0]
        assert "brain layout does not match" in r.error
        assert (r.end_reason, r.group) == ("blowup", "blowup")
