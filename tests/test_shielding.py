"""Film shielding (`aero.film_shielding`, docs/model.md "Film shielding"): a
film patch's force scales with the share of it that no other film covers
along its normal at rest, so stacked films lift once; off, every triangle
lifts in full (the paper's sum), bit for bit as before."""

from __future__ import annotations

import json
from pathlib import Path

import mujoco
import numpy as np
import pytest

from patagia import _core
from patagia.model.config import Config, ConfigError
from patagia.model.genome import Genome, random_genome
from patagia.sim import pyloop
from patagia.sim.develop import develop
from patagia.sim.episode import episode_settings, fly

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"

_BODY = """<mujoco><option timestep="0.005"/><worldbody><body name="plate">
<freejoint/><geom type="sphere" size="0.05" mass="1"/></body></worldbody></mujoco>"""

# a right triangle of 0.5 m^2 in the plane z = h, normal up
LOWER = [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]


def _plate(films: list, shielding: bool, n: int = 2) -> tuple:
    """A free body carrying `films` (triangles in its frame), no fuselage
    cylinder, no tail, no servos: only the films make aerodynamic force."""
    model = mujoco.MjModel.from_xml_string(_BODY)
    spec = _core.CreatureSpec()
    spec.fuselage_body = 1
    spec.film_vertices = np.asarray(films, dtype=np.float64).ravel().tolist()
    spec.film_body = [1] * len(films)
    spec.film_subdivisions = n
    spec.film_shielding = shielding
    spec.cycle, spec.mass = 0.4, 1.0
    return model, _core.Creature(model, spec)


def _wrench(model, core, vel=(20.0, 0.0, -3.0), spin=(0.0, 0.0, 0.0)) -> np.ndarray:
    """(nbody, 6) aerodynamic wrench at 1000 m, moving at `vel` and turning at `spin`."""
    qpos = model.qpos0.copy()
    qpos[2] = 1000.0
    qvel = np.zeros(model.nv)
    qvel[:3], qvel[3:6] = vel, spin
    return _core.aero_wrench(core, qpos, qvel, episode_settings(Config()).aero, 0.0, 0.0, 0.0)


def _shifted(tri: list, dx: float = 0.0, dy: float = 0.0, dz: float = 0.0) -> list:
    return [[x + dx, y + dy, z + dz] for x, y, z in tri]


def test_two_coincident_films_lift_like_one():
    one = _wrench(*_plate([LOWER], shielding=True))
    for stack in (2, 3):
        films = [LOWER] * stack
        on = _wrench(*_plate(films, shielding=True))
        off = _wrench(*_plate(films, shielding=False))
        np.testing.assert_allclose(on, one, rtol=1e-12)  # level: each keeps 1/stack
        np.testing.assert_allclose(off, stack * one, rtol=1e-12)  # the paper's sum
        _, core = _plate(films, shielding=True)
        np.testing.assert_allclose(core.film_patches["exposed"], 1.0 / stack, rtol=1e-12)
    # one a hair above the other: the upper lifts in full, the lower not at all
    _, core = _plate([LOWER, _shifted(LOWER, dz=1e-6)], shielding=True)
    assert core.film_patches["exposed"].tolist() == [0.0] * 4 + [1.0] * 4


def test_films_overlapping_in_one_plane_share_the_overlap_alike():
    # LOWER and its mirror image about x = 0.25 (the left and right wing of a
    # flat creature whose wings cross): the overlap, 0.3125 m^2, counts once,
    # half to each, whatever their order
    mirror = [[0.5, 0.0, 0.0], [0.5, 1.0, 0.0], [-0.5, 0.0, 0.0]]
    for films in ([LOWER, mirror], [mirror, LOWER]):
        patches = _plate(films, shielding=True)[1].film_patches
        exposed = (patches["area"] * patches["exposed"]).reshape(2, -1).sum(axis=1)
        assert exposed[0] == pytest.approx(exposed[1], rel=1e-12)
        assert exposed.sum() == pytest.approx(1.0 - 0.3125, abs=0.02)


def test_disjoint_films_are_unchanged_bit_for_bit():
    # side by side, one higher than the other: nothing covers anything from above
    films = [LOWER, _shifted(LOWER, dx=1.5, dz=0.3), _shifted(LOWER, dy=-2.0, dz=-0.2)]
    on, off = _plate(films, shielding=True), _plate(films, shielding=False)
    assert on[1].film_patches["exposed"].tolist() == [1.0] * 12
    for spin in ((0.0, 0.0, 0.0), (0.4, -1.0, 2.0)):
        np.testing.assert_array_equal(_wrench(*on, spin=spin), _wrench(*off, spin=spin))


def _half_cover() -> list:
    """A film 0.1 m above LOWER whose shadow covers LOWER exactly where x <= 0.5:
    3/4 of LOWER's area (the integral of 1 - x over [0, 0.5] is 0.375 of 0.5)."""
    return [[-2.0, -2.0, 0.1], [0.5, -2.0, 0.1], [0.5, 4.0, 0.1]]


def test_partial_overlap_scales_the_covered_film_between():
    films = [LOWER, _half_cover()]
    model, core = _plate(films, shielding=True)
    patches = core.film_patches
    lower = slice(0, 4)
    exposed = float((patches["area"][lower] * patches["exposed"][lower]).sum()) / 0.5
    assert exposed == pytest.approx(0.25, abs=0.02)  # sampled: 64 points a patch
    assert patches["exposed"][4:].tolist() == [1.0] * 4  # nothing above the cover
    # a pure translation: every patch sees one stream, so force is linear in area
    top = _wrench(*_plate([_half_cover()], shielding=True))
    low = _wrench(*_plate([LOWER], shielding=True))
    on = _wrench(model, core)
    np.testing.assert_allclose(on[1, :3], top[1, :3] + exposed * low[1, :3], rtol=1e-9)
    lift_on, lift_off = on[1, 2], _wrench(*_plate(films, shielding=False))[1, 2]
    assert top[1, 2] < lift_on < lift_off
    # the same pair with the cover below: now LOWER is whole and the cover is the shaded one
    below = [LOWER, _shifted(_half_cover(), dz=-0.2)]
    flipped = _plate(below, shielding=True)[1].film_patches["exposed"]
    assert flipped[:4].tolist() == [1.0] * 4 and flipped[4:].min() < 1.0


def test_a_film_seen_edge_on_shades_nothing():
    wall = [[0.2, 0.0, -0.5], [0.2, 1.0, -0.5], [0.2, 0.0, 0.5]]  # vertical, across LOWER
    _, core = _plate([LOWER, wall], shielding=True)
    assert core.film_patches["exposed"].tolist() == [1.0] * 8


def test_the_factor_is_the_rest_pose_exposure():
    g = Genome.from_dict(json.loads((EXAMPLES / "energy_roll_seed1.json").read_text()))
    cfg = Config()
    cfg.aero.film_shielding = True
    c = develop(g, cfg)
    exposed = c.core.film_patches["exposed"]
    np.testing.assert_array_equal(c.core.film_exposure(c.model.qpos0), exposed)
    assert 0.0 <= exposed.min() < 1.0 and exposed.max() == 1.0
    # off: every patch whole, though the same films overlap
    off = develop(g, Config())
    assert off.core.film_patches["exposed"].tolist() == [1.0] * len(exposed)
    np.testing.assert_array_equal(off.core.film_exposure(off.model.qpos0), exposed)


def test_off_by_default_and_a_bool():
    assert Config().aero.film_shielding is False
    cfg = Config()
    cfg.apply_overrides(["aero.film_shielding=true"])
    assert cfg.aero.film_shielding is True
    with pytest.raises(ConfigError, match="true or false"):
        Config().apply_overrides(["aero.film_shielding=1"])


@pytest.fixture(scope="module")
def shielded() -> list:
    cfg = Config()
    cfg.aero.film_shielding = True
    g = Genome.from_dict(json.loads((EXAMPLES / "energy_roll_seed1.json").read_text()))
    return [develop(g, cfg), develop(random_genome(np.random.default_rng(0), cfg.genome,
                                                   segments=7), cfg)]


def test_pyloop_mirrors_shielding(shielded):
    cfg = Config()
    cfg.aero.film_shielding = True
    s = episode_settings(cfg, steps=40)
    rng = np.random.default_rng(5)
    for c in shielded:
        pl = pyloop.plan(c)
        films = c.core.film_patches
        np.testing.assert_array_equal(pl.patches.exposed[:len(films["area"])], films["exposed"])
        m, d = c.model, mujoco.MjData(c.model)
        d.qpos[2] = 1000.0
        d.qpos[7:] = rng.uniform(-0.5, 0.5, size=m.nq - 7)
        d.qvel[:] = rng.normal(size=m.nv) * 3
        d.qvel[0] += 50.0
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        mujoco.mj_comVel(m, d)
        pyloop.apply_aero(m, d, s.aero, pl)
        g = c.genome
        ref = _core.aero_wrench(c.core, d.qpos.copy(), d.qvel.copy(), s.aero, g.tail.bend, 0.0,
                                g.tail.spread)
        np.testing.assert_allclose(d.xfrc_applied, ref, rtol=0, atol=1e-12 * np.abs(ref).max())
        py, cpp = pyloop.run_episode(c, s, pl), fly([c], s)[0]
        assert py.end_reason == cpp.end_reason and py.steps == cpp.steps
        for key in ("fitness", "distance_forward", "mean_speed", "mean_sink_rate"):
            assert getattr(py, key) == pytest.approx(getattr(cpp, key), rel=1e-6), key


def test_shielding_changes_an_overlapping_flight(shielded):
    cfg = Config()
    s = episode_settings(cfg, steps=40)
    off = develop(shielded[0].genome, cfg)
    a, b = fly([shielded[0]], s)[0], fly([off], s)[0]
    assert a.final_position != b.final_position


# 10 s flights with the option off (float.hex): the most overlapped example,
# and the bench's random creature. Recorded at 60a47ec, before the option
# existed, again when the servo law moved to the substep's end (issue 20:
# converged servo power), which changes every flight, and again when its
# Newton step reused MuJoCo's factors (round-off, which the random creature's
# tumble grows from 1e-15 at 0.25 s to 5% at 10 s)
BEFORE = {
    "energy_roll_seed1": {
        "fitness": "0x1.29851f3556a1dp+9", "distance_forward": "0x1.9f647ef9def7dp+8",
        "mean_speed": "0x1.51584df3eb4a6p+5", "mean_sink_rate": "-0x1.6fd09c18e6740p+2",
        "mean_power_per_kg": "0x1.ec668ce6afad4p+4"},
    "random_seed0_7": {
        "fitness": "0x1.2cbcde272e250p+8", "distance_forward": "0x1.6ddabdb5f0928p+7",
        "mean_speed": "0x1.7919fd9f5162fp+5", "mean_sink_rate": "-0x1.2ae7b0c361bb0p+5",
        "mean_power_per_kg": "0x1.a75b7183c7514p+8"},
}


def test_off_flies_bit_for_bit_as_before_the_option():
    cfg = Config()
    genomes = {
        "energy_roll_seed1": Genome.from_dict(
            json.loads((EXAMPLES / "energy_roll_seed1.json").read_text())),
        "random_seed0_7": random_genome(np.random.default_rng(0), cfg.genome, segments=7)}
    s = episode_settings(cfg, steps=200)
    for name, g in genomes.items():
        r = fly([develop(g, cfg)], s)[0]
        assert (r.end_reason, r.steps, r.time_aloft) == ("timeout", 200, 10.0)
        assert {k: float(getattr(r, k)).hex() for k in BEFORE[name]} == BEFORE[name], name


def test_mirror_image_wings_are_shaded_alike():
    # the glider's flat wings overlap in one plane, where the two sides'
    # coordinates round differently: each left patch gets its right twin's value
    cfg = Config()
    cfg.aero.film_shielding = True
    for name in ("glider", "energy_slow_seed1"):
        c = develop(Genome.from_dict(json.loads((EXAMPLES / f"{name}.json").read_text())), cfg)
        exposed = c.core.film_patches["exposed"]
        left, right = np.split(exposed, 2)
        assert sorted(left.tolist()) == sorted(right.tolist()), name
        assert left.min() < 1.0, name
