"""The C++ core trusts no number it is handed, and what is loaded has ranges.

A network output that is NaN (weights so large that a sum reaches inf - inf),
a control or force that is not finite: the flight ends as a blow-up, never as
a signal. A number the core is handed (settings, creature, path, brain) that
is not finite, out of range or an index outside the model is refused where it
comes in (ValueError) or makes that flight an error result. Brain weights and
path waypoints beyond their documented bounds are refused at load with one
line, and the reported metrics are finite or None, so `simulate --json` is
valid JSON. The flights run in subprocesses: a crash is a failed test, not a
dead pytest."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from patagia.model.brain import MAX_WEIGHT, Brain, BrainError
from patagia.model.paths import MAX_EXTENT, MAX_LENGTH, FlightPath, PathError, load_path
from patagia.sim.episode import END_REASONS, Result

EXAMPLES = Path(__file__).parent.parent / "examples"
CREATURE = EXAMPLES / "energy_slow_seed1.json"
BRAIN = EXAMPLES / "energy_slow_seed1_course_brain.json"
FLOATS = ("fitness", "time_aloft", "distance_forward", "mean_speed", "mean_sink_rate",
          "mean_power_per_kg", "path_fitness", "mean_path_distance", "max_path_distance",
          "completion")


def run_python(script: str, *args: str, timeout: float = 300) -> list[dict]:
    """The JSON lines a script prints; its exit must be clean (no signal)."""
    proc = subprocess.run([sys.executable, "-c", script, *args], capture_output=True, text=True,
                          timeout=timeout)
    done = proc.stdout.strip().splitlines()
    assert proc.returncode == 0, (f"exit {proc.returncode} after {done[-1:] or 'nothing'}: "
                                  f"{proc.stderr[-1500:]}")
    return [json.loads(line) for line in done]


def patagia(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "patagia.cli", *args], capture_output=True,
                          text=True, timeout=300)


def strict_json(text: str):
    """JSON as the standard has it: NaN and Infinity are not JSON."""
    def refuse(constant: str):
        raise ValueError(f"{constant} is not JSON")
    return json.loads(text, parse_constant=refuse)


# ------------------------------------------------------- network outputs
_WEIGHTS_SCRIPT = """
import json, sys
import numpy as np
from patagia.model.brain import Layout
from patagia.model.config import Config
from patagia.model.genome import Genome, random_genome
from patagia.model.paths import builtin
from patagia.sim.develop import develop
from patagia.sim.episode import core_brain, core_path, episode_settings, fly

examples = sys.argv[1]
cfg = Config()
creatures = {n: develop(Genome.load(f"{examples}/{n}.json", cfg.genome), cfg)
             for n in ("energy_slow_seed1", "energy_roll_seed1", "glider")}
for seed in (1, 2):
    creatures[f"random{seed}"] = develop(random_genome(np.random.default_rng(seed), cfg.genome),
                                         cfg)

def weights(kind, n):
    if kind == "signs_1e308":
        return np.random.default_rng(1).choice([-1e308, 1e308], n)
    if kind == "alternate_1e308":
        return np.where(np.arange(n) % 2 == 0, 1e308, -1e308)
    return np.full(n, float(kind))

for name, c in creatures.items():
    layout = Layout.for_genome(c.genome, 0.5)
    for kind in ("1e308", "-1e308", "alternate_1e308", "signs_1e308", "1e300"):
        for path in ("course", "straight"):
            s = episode_settings(cfg, steps=100)
            s.check_time = 5.0
            r = fly([c], s, 1, [core_brain(layout, weights(kind, layout.n_weights))],
                    [core_path(builtin(path), cfg)])[0]
            out = {k: getattr(r, k) for k in ("end_reason", "group", "error", "steps",
                                              "fitness", "time_aloft", "distance_forward",
                                              "mean_speed", "mean_sink_rate",
                                              "mean_power_per_kg", "path_fitness",
                                              "mean_path_distance", "max_path_distance",
                                              "completion")}
            print(json.dumps(dict(out, creature=name, weights=kind, path=path)), flush=True)
"""


def test_nan_network_outputs_end_the_flight_as_a_blowup_not_a_signal():
    """Weights of ±1e308 (finite) on examples and random creatures, on two
    paths: a sum that overflows both ways is NaN, which used to reach the
    cycle point's integer cast (signal 11); now such a flight is a blow-up."""
    flights = run_python(_WEIGHTS_SCRIPT, str(EXAMPLES))
    assert len(flights) == 5 * 5 * 2
    for f in flights:
        assert f["end_reason"] in END_REASONS and f["error"] == "", f
        assert all(math.isfinite(f[k]) for k in FLOATS), f
        if f["end_reason"] == "blowup":
            assert f["group"] == "blowup", f
    mixed = [f for f in flights if f["weights"] == "signs_1e308"]
    assert all(f["end_reason"] == "blowup" for f in mixed), mixed
    assert any(f["end_reason"] == "blowup" for f in flights if f["weights"] == "1e308")


# ------------------------------------------------- what the core is handed
_CORE_SCRIPT = """
import json, sys, types
import mujoco
import numpy as np
from patagia import _core
from patagia.model.brain import Layout
from patagia.model.config import Config
from patagia.model.genome import Genome
from patagia.model.paths import builtin
from patagia.sim.develop import develop
from patagia.sim.episode import aero_params, core_brain, core_path, episode_settings, fly

cfg = Config()
glider = develop(Genome.load(sys.argv[1], cfg.genome), cfg)
layout = Layout.for_genome(glider.genome, 0.5)

def outcome(r):
    return {"end_reason": r.end_reason, "group": r.group, "error": r.error, "steps": r.steps,
            "finite": all(np.isfinite(getattr(r, k)) for k in (
                "fitness", "time_aloft", "mean_speed", "path_fitness", "mean_path_distance",
                "max_path_distance", "completion"))}

def stage2(field, value):
    s = episode_settings(cfg, steps=40)
    s.check_time = 2.0
    if field.startswith("aero."):
        a = s.aero
        setattr(a, field[5:], value)
        s.aero = a
    else:
        setattr(s, field, value)
    return outcome(fly([glider], s, 1, [core_brain(layout, np.full(layout.n_weights, 0.1))],
                       [core_path(builtin("course"), cfg)])[0])

def stage1(field, value):
    s = episode_settings(cfg, steps=40)
    setattr(s, field, value)
    return outcome(fly([glider], s)[0])

def spec(field, value):
    sp = develop(glider.genome, cfg).spec
    old = getattr(sp, field)
    setattr(sp, field, [value] + list(old[1:]) if isinstance(old, list) else value)
    core = _core.Creature(glider.model, sp)
    return outcome(fly([types.SimpleNamespace(core=core)], episode_settings(cfg, steps=40))[0])

two = np.array([[0.0, 0.0, 0.0], [10.0, 0.0, 0.0]])
cases = {
    "settings.control_dt=nan": lambda: stage2("control_dt", float("nan")),
    "settings.altitude=nan": lambda: stage2("altitude", float("nan")),
    "settings.speed=nan": lambda: stage2("speed", float("nan")),
    "settings.ka=nan": lambda: stage2("ka", float("nan")),
    "settings.k1=inf": lambda: stage2("k1", float("inf")),
    "settings.cycle_min=0": lambda: stage2("cycle_min", 0.0),
    "settings.tail_bend_min=1": lambda: stage2("tail_bend_min", 1.0),
    "settings.penalty_blowup=nan": lambda: stage2("penalty_blowup", float("nan")),
    "settings.position_scale=nan": lambda: stage2("position_scale", float("nan")),
    "settings.position_scale=1e308": lambda: stage2("position_scale", 1e308),
    "settings.blowup_speed=nan": lambda: stage2("blowup_speed", float("nan")),
    "aero.rho=nan": lambda: stage2("aero.rho", float("nan")),
    "aero.rho=1e308": lambda: stage2("aero.rho", 1e308),
    "stage1.substeps=0": lambda: stage1("substeps", 0),
    "stage1.roll_rate=inf": lambda: stage1("roll_rate", float("inf")),
    "creature.fuselage_body=-1": lambda: spec("fuselage_body", -1),
    "creature.film_body=99": lambda: spec("film_body", 99),
    "creature.act_qposadr=9999": lambda: spec("act_qposadr", 9999),
    "creature.act_kp=0": lambda: spec("act_kp", 0.0),
    "creature.act_points=nan": lambda: spec("act_points", float("nan")),
    "creature.mass=0": lambda: spec("mass", 0.0),
    "creature.cycle=nan": lambda: spec("cycle", float("nan")),
    "creature.model_without_free_joint": lambda: _core.Creature(mujoco.MjModel.from_xml_string(
        "<mujoco><worldbody><body><geom size='0.1'/></body></worldbody></mujoco>"),
        glider.spec).film_patches["area"].size,
    "path.points=1e308": lambda: _core.Path(two * 1e308, 3, 1.0, 5.0).length,
    "path.lookahead=-1": lambda: _core.Path(two, -1, 1.0, 5.0).length,
    "path.at(nan)": lambda: list(_core.Path(two, 3, 1.0, 5.0).at(float("nan"))),
    "path.closest_point(nan)": lambda: _core.Path(two, 3, 1.0, 5.0).closest_point(
        np.full(3, np.nan), 0)[2],
    "brain.w1=nan": lambda: _core.Brain(1, 1, 1, np.array([np.nan]), np.array([0.0])).n_in,
    "controller(t=nan)": lambda: _core.controller(np.array([0.0, 1.0, -1.0]), 0.4, float("nan")),
    "controller(t=inf)": lambda: _core.controller(np.array([0.0, 1.0, -1.0]), 0.4, float("inf")),
    "aero_wrench(qpos=nan)": lambda: _core.aero_wrench(
        glider.core, np.full(glider.model.nq, np.nan), np.zeros(glider.model.nv),
        aero_params(cfg), 0.0, 0.0, 1.0).shape[0],
    "bare_steps(substeps=0)": lambda: bare_steps_without_substeps(),
    "creature.cycle=1e-300": lambda: spec("cycle", 1e-300),  # used to hang: last
}

def bare_steps_without_substeps():
    s = episode_settings(cfg, steps=1)
    s.substeps = 0
    return _core.bare_steps(glider.core, s, 10)

for name, case in cases.items():
    try:
        got = {"value": case()}
    except ValueError as e:
        got = {"refused": str(e)}
    print(json.dumps(dict(got, case=name)), flush=True)
"""

# case -> what it must give: ("error", fragment) an error result naming it;
# ("refused", fragment) ValueError where it comes in; ("blowup", None) a blow-up
# with no error; ("value", v) a plain value
EXPECTED = {
    "settings.control_dt=nan": ("error", "control_dt"),
    "settings.altitude=nan": ("error", "settings.altitude"),
    "settings.speed=nan": ("error", "settings.speed"),
    "settings.ka=nan": ("error", "settings.ka"),
    "settings.k1=inf": ("error", "settings.k1"),
    "settings.cycle_min=0": ("error", "cycle_min"),
    "settings.tail_bend_min=1": ("error", "tail_bend_min"),
    "settings.penalty_blowup=nan": ("error", "settings.penalty_blowup"),
    "settings.position_scale=nan": ("error", "settings.position_scale"),
    "settings.position_scale=1e308": ("blowup", None),
    "settings.blowup_speed=nan": ("error", "settings.blowup_speed"),
    "aero.rho=nan": ("error", "aero.rho"),
    "aero.rho=1e308": ("blowup", None),
    "stage1.substeps=0": ("error", "substeps"),
    "stage1.roll_rate=inf": ("error", "settings.roll_rate"),
    "creature.fuselage_body=-1": ("refused", "fuselage_body"),
    "creature.film_body=99": ("refused", "film_body"),
    "creature.act_qposadr=9999": ("refused", "qposadr"),
    "creature.act_kp=0": ("refused", "act_kp"),
    "creature.act_points=nan": ("refused", "control points"),
    "creature.mass=0": ("refused", "mass"),
    "creature.cycle=nan": ("refused", "cycle"),
    "creature.model_without_free_joint": ("refused", "free joint"),
    "path.points=1e308": ("refused", "coordinate"),
    "path.lookahead=-1": ("refused", "lookahead"),
    "path.at(nan)": ("value", [0.0, 0.0, 0.0]),
    "path.closest_point(nan)": ("refused", "position"),
    "brain.w1=nan": ("refused", "finite"),
    "controller(t=nan)": ("nan", None),
    "controller(t=inf)": ("nan", None),
    "aero_wrench(qpos=nan)": ("refused", "qpos"),
    "bare_steps(substeps=0)": ("refused", "substeps"),
    "creature.cycle=1e-300": ("error", "cycle duration must be at least one physics substep"),
}


def test_numbers_the_core_is_handed_are_checked_where_they_come_in():
    """Settings, creature specs, paths, brains and the bound helpers with NaN,
    infinite, huge, out-of-range or non-index values: each is refused
    (ValueError), an error result that names it, or a blow-up; none is a
    signal, a hang, or a NaN in a result. (At 98a187b NaN altitude or speed,
    fuselage_body -1, position_scale 1e308 and a NaN controller time were
    signal 11, substeps 0 in bare_steps an integer division by zero, a 1e-300
    s cycle a hang, NaN ka a NaN fitness, and a NaN arc length read past the
    path's end.)"""
    got = {c["case"]: c for c in run_python(_CORE_SCRIPT, str(EXAMPLES / "glider.json"),
                                            timeout=240)}
    assert set(got) == set(EXPECTED)
    for case, (kind, want) in EXPECTED.items():
        g = got[case]
        if kind == "refused":
            assert want in g.get("refused", ""), (case, g)
        elif kind in ("error", "blowup"):
            r = g.get("value")
            assert isinstance(r, dict), (case, g)
            assert r["end_reason"] == "blowup" and r["finite"], (case, r)
            if kind == "error":
                assert want in r["error"], (case, r)
            else:
                assert r["error"] == "" and r["group"] == "blowup", (case, r)
        elif kind == "nan":
            assert g.get("value") is None or math.isnan(g["value"]), (case, g)
        else:
            assert g.get("value") == want, (case, g)


# ------------------------------------------------------ reported metrics
def test_reported_metrics_are_finite_or_none_so_json_is_valid():
    r = Result(fitness=math.inf, mean_speed=math.nan, time_aloft=3.0,
               final_position=[math.nan, 0.0, 1.0], path_fitness=-math.inf, completion=0.5)
    m = {**r.metrics(), **r.path_metrics()}
    assert m["fitness"] is None and m["mean_speed"] is None and m["path_fitness"] is None
    assert m["final_position"] == [None, 0.0, 1.0]
    assert m["time_aloft"] == 3.0 and m["completion"] == 0.5
    assert strict_json(json.dumps(m, allow_nan=False)) == m
    assert r.fitness == math.inf  # the Result itself keeps what the core computed


def test_simulate_json_of_a_blowup_is_valid_json():
    p = patagia("simulate", str(EXAMPLES / "glider.json"), "--seconds", "2", "--json",
                "--set", "sim.blowup_speed=1")
    assert p.returncode == 0, p.stderr
    out = strict_json(p.stdout)
    assert out["end_reason"] == "blowup"
    assert all(out[k] is None or math.isfinite(out[k]) for k in FLOATS if k in out)


# ------------------------------------------------------------ load ranges
def _brain_with(weights_of) -> dict:
    data = json.loads(BRAIN.read_text())
    data["weights"] = weights_of(len(data["weights"]))
    return data


@pytest.mark.parametrize("bad", [1e308, -1e308, 1e300, MAX_WEIGHT * (1 + 1e-12), -2e6])
def test_brain_weights_beyond_the_bound_are_refused(bad):
    data = _brain_with(lambda n: [0.5] * (n - 1) + [bad])
    with pytest.raises(BrainError, match=r"brain\.weights\[\d+\] = .*within ±1e\+06"):
        Brain.from_dict(data)


def test_brain_weights_at_the_bound_load():
    data = _brain_with(lambda n: [MAX_WEIGHT if k % 2 else -MAX_WEIGHT for k in range(n)])
    assert np.abs(Brain.from_dict(data).weights).max() == MAX_WEIGHT


def _waypoints_error(points) -> str:
    with pytest.raises(PathError) as e:
        FlightPath("p", np.array(points, dtype=float))
    return str(e.value)


def test_path_waypoints_beyond_the_bounds_are_refused():
    assert "beyond ±1e+06 m" in _waypoints_error([[0, 0, 0], [1e308, 0, 0]])
    assert "beyond ±1e+06 m" in _waypoints_error([[0, 0, 0], [10, 0, 0], [0, 0, -2e6]])
    # each coordinate within the box, but one leg longer than MAX_EXTENT
    leg = _waypoints_error([[0, 0, 0], [9e5, 0, 0], [-9e5, 0, 0]])
    assert "waypoints 1 and 2" in leg and "more than 1e+06 m" in leg
    # every leg within bounds, the whole path longer than MAX_LENGTH
    zigzag = [[0.0, 0.0, 0.0]] + [[9e5 * (k % 2), 0.0, 0.0] for k in range(1, 13)]
    assert "more than 1e+07 m" in _waypoints_error(zigzag)
    FlightPath("edge", np.array([[0.0, 0.0, 0.0], [MAX_EXTENT, 0.0, 0.0]]))
    assert MAX_LENGTH > MAX_EXTENT


def test_path_file_beyond_the_bound_is_refused_at_load(tmp_path):
    f = tmp_path / "far.json"
    f.write_text(json.dumps({"format": "patagia.path", "version": 1, "name": "far",
                             "waypoints": [[0, 0, 0], [1e308, 0, -1e308], [-1e308, 1e308, 0]]}))
    with pytest.raises(PathError, match="beyond"):
        load_path(f)


def test_the_commands_refuse_out_of_range_brains_and_paths_with_one_line(tmp_path):
    """At 98a187b `simulate --brain` and `train --init` with 1e308 weights
    died of signal 11, and a ±1e308 path made `train` crash leaving a run
    folder without a checkpoint and `simulate --json` print NaN/Infinity."""
    brain = tmp_path / "huge.json"
    brain.write_text(json.dumps(_brain_with(lambda n: [1e308] * n)))
    path = tmp_path / "far.json"
    path.write_text(json.dumps({"format": "patagia.path", "version": 1, "name": "far",
                                "waypoints": [[0, 0, 0], [1e308, 0, 0], [1e308, 1e308, 0]]}))
    runs = {
        "simulate --brain": ("simulate", str(CREATURE), "--brain", str(brain), "--path",
                             "course", "--seconds", "2", "--json"),
        "simulate --path": ("simulate", str(CREATURE), "--brain", str(BRAIN), "--path",
                            str(path), "--seconds", "2", "--json"),
        "train --init": ("train", "--creature", str(CREATURE), "--path", "left", "--init",
                         str(brain), "--out", str(tmp_path / "run_init"), "--quiet",
                         "--set", "stage2.population=4", "--set", "stage2.generations=1",
                         "--set", "stage2.steps=20"),
        "train --path": ("train", "--creature", str(CREATURE), "--path", str(path), "--out",
                         str(tmp_path / "run_path"), "--quiet", "--set",
                         "stage2.population=4", "--set", "stage2.generations=1",
                         "--set", "stage2.steps=20"),
    }
    for what, args in runs.items():
        p = patagia(*args)
        assert p.returncode == 2, (what, p.returncode, p.stderr[-800:])
        lines = p.stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("patagia: "), (what, p.stderr)
        assert ("±1e+06" in lines[0]) and not p.stdout, (what, lines[0])
    assert not (tmp_path / "run_init").exists() and not (tmp_path / "run_path").exists()


def test_weights_at_the_bound_fly_and_report_valid_json(tmp_path):
    """What the range lets through still flies: ±1e6 weights of random sign
    (outputs saturate; no sum comes near overflow) give a flight and valid
    JSON, a blow-up at worst."""
    rng = np.random.default_rng(3)
    brain = tmp_path / "edge.json"
    brain.write_text(json.dumps(_brain_with(
        lambda n: rng.choice([-MAX_WEIGHT, MAX_WEIGHT], n).tolist())))
    p = patagia("simulate", str(CREATURE), "--brain", str(brain), "--path", "course",
                "--seconds", "5", "--json")
    assert p.returncode == 0, p.stderr[-800:]
    out = strict_json(p.stdout)
    assert out["end_reason"] in END_REASONS
    assert all(out[k] is not None and math.isfinite(out[k]) for k in FLOATS)
