"""One flight, flown and recorded (sim/flight.py): the `Flight` that simulate,
render, plot, view and `patagia.fly` share holds the C++ recording as
documented, recording changes no metric, and `sound()` cuts a blow-up."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import patagia
from patagia.errors import InputError
from patagia.model.brain import Brain, Layout
from patagia.model.config import Config
from patagia.model.genome import random_genome
from patagia.model.paths import builtin
from patagia.sim.develop import develop
from patagia.sim.episode import episode_settings, fly
from patagia.sim.flight import Flight, fly_one

STEPS = 30


@pytest.fixture(scope="module")
def cfg() -> Config:
    return Config()


@pytest.fixture(scope="module")
def creature(cfg):
    return develop(random_genome(np.random.default_rng(7), cfg.genome), cfg)


@pytest.fixture(scope="module")
def brain(creature, cfg):
    layout = Layout.for_genome(creature.genome, cfg.stage2.hidden_ratio)
    return Brain(creature.genome, layout,
                 np.random.default_rng(1).normal(0.0, 0.3, layout.n_weights))


def test_patagia_fly_is_the_one_flight_function():
    assert patagia.fly is fly_one and patagia.Flight is Flight


def test_a_flight_holds_the_recording_in_the_documented_shapes(creature, cfg):
    f = fly_one(creature, cfg, STEPS)
    rec = f.result.recording
    m = creature.model
    assert f.rows == STEPS + 1
    np.testing.assert_allclose(f.time, np.arange(STEPS + 1) * cfg.sim.control_dt)
    assert f.qpos.shape == (f.rows, m.nq) and f.qvel.shape == (f.rows, m.nv)
    assert f.joint_target.shape == (f.rows, m.nu) and f.energy.shape == (f.rows,)
    assert f.tail.shape == (f.rows, 3)
    for name, key in (("qpos", "qpos"), ("qvel", "qvel"), ("joint_target", "target"),
                      ("energy", "energy"), ("tail", "tail_pose"), ("time", "time")):
        np.testing.assert_array_equal(getattr(f, name), rec[key])
    np.testing.assert_array_equal(f.position, rec["qpos"][:, :3])
    assert f.outputs is f.path is f.path_world is f.path_target is None
    assert f.row(0.0) == 0 and f.row(0.074) == 1 and f.row(99.0) == STEPS


def test_recording_changes_no_metric(creature, cfg, brain):
    """simulate always records now: its metrics are those of the unrecorded flight."""
    plain = fly([creature], episode_settings(cfg, steps=STEPS))[0]
    assert fly_one(creature, cfg, STEPS).result.metrics() == plain.metrics()
    assert plain.recording is None


def test_a_brain_flight_holds_its_path_target_and_outputs(creature, cfg, brain):
    path = builtin("left", cfg.stage2.path_glide_ratio)
    f = fly_one(creature, cfg, STEPS, brain, path)
    rec = f.result.recording
    assert f.path is path
    np.testing.assert_array_equal(f.path_world, path.world(cfg.sim.altitude))
    np.testing.assert_array_equal(f.path_target, rec["path_target"])
    np.testing.assert_array_equal(f.outputs, rec["outputs"])
    assert f.outputs.shape == (f.rows, brain.layout.n_out)
    # the default length is the stage's episode
    short = Config()
    short.apply_overrides(["fitness.steps=12", "stage2.steps=14"])
    assert fly_one(creature, short).rows == 13
    assert fly_one(creature, short, brain=brain, path=path).rows == 15
    with pytest.raises(InputError, match="both or neither"):
        fly_one(creature, cfg, STEPS, brain=brain)


def test_sound_cuts_every_row_field_before_a_blow_up(creature, cfg, brain):
    f = fly_one(creature, cfg, STEPS, brain, builtin("left", cfg.stage2.path_glide_ratio))
    assert f.sound() is f  # nothing to cut
    q = f.qpos.copy()
    q[12:, 0] = np.nan
    q[11, 2] = 1e9
    blown = dataclasses.replace(f, qpos=q).sound()
    assert blown.rows == 11
    for name in ("time", "qpos", "qvel", "joint_target", "energy", "tail", "outputs",
                 "path_target"):
        np.testing.assert_array_equal(getattr(blown, name), getattr(f, name)[:11]
                                      if name != "qpos" else q[:11])
    np.testing.assert_array_equal(blown.path_world, f.path_world)
    assert blown.result is f.result
    q[0, 0] = np.inf
    assert dataclasses.replace(f, qpos=q).sound().rows == 1  # the start, at least


def test_fly_many_gives_fly_ones_flights_on_any_number_of_threads(cfg):
    from patagia.sim.flight import fly_many

    creatures = [develop(random_genome(np.random.default_rng(s), cfg.genome), cfg)
                 for s in range(3)]
    one = [fly_one(c, cfg, 40) for c in creatures]
    for threads in (1, 2):
        many = fly_many(creatures, cfg, 40, threads)
        for a, b in zip(one, many, strict=True):
            assert b is not None and b.outputs is None and b.path is None
            for f in ("time", "qpos", "qvel", "joint_target", "energy", "tail"):
                assert np.array_equal(getattr(a, f), getattr(b, f)), f
            assert a.result.metrics() == b.result.metrics()


def test_a_flight_leaves_mujocos_callbacks_as_it_found_them(creature, cfg):
    """The core turns MuJoCo's stage timers (mjcb_time, set by the mujoco
    package) off while it flies, and its error and warning handlers over:
    after a flight, on any number of threads, each is back as it was."""
    import ctypes
    from pathlib import Path

    import mujoco
    lib = ctypes.CDLL(str(next(Path(mujoco.__file__).parent.glob("libmujoco.so*"))))
    names = ("mjcb_time", "mju_user_error", "mju_user_warning")
    before = [ctypes.c_void_p.in_dll(lib, n).value for n in names]
    fly([creature] * 3, episode_settings(cfg, steps=5), threads=2)
    assert [ctypes.c_void_p.in_dll(lib, n).value for n in names] == before
