"""The files under examples/: every genome loads and flies, every brain belongs
to an example genome, and every example course brain still flies the course as
examples/README.md and benchmarks/RESULTS.md record."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from patagia.model.config import Config
from patagia.model.genome import Genome
from patagia.model.paths import FOLLOWED, held_out_path
from patagia.runs import brain_config, load_brain
from patagia.sim.develop import develop
from patagia.sim.flight import fly_one

EXAMPLES = Path(__file__).parent.parent / "examples"


def _examples(kind: str) -> list[str]:
    return sorted(p.name for p in EXAMPLES.glob("*.json")
                  if json.loads(p.read_text()).get("format") == f"patagia.{kind}")


@pytest.mark.parametrize("name", _examples("genome"))
def test_example_genomes_load_and_fly(name):
    """Every genome under examples/ is valid under the default ranges and flies
    (a few seconds, as the README's `simulate` would)."""
    from patagia.sim.flight import fly_one

    cfg = Config()
    g = Genome.load(EXAMPLES / name, cfg.genome)
    r = fly_one(develop(g, cfg), cfg, steps=40).result
    assert r.end_reason == "timeout" and r.time_aloft == pytest.approx(2.0)


@pytest.mark.parametrize("name", _examples("brain"))
def test_example_brains_load_and_belong_to_an_example_genome(name):
    from patagia.model.brain import Brain

    brain = Brain.load(EXAMPLES / name)
    genomes = [Genome.load(EXAMPLES / g).to_dict() for g in _examples("genome")]
    assert brain.genome.to_dict() in genomes


# The course brain kept in examples/, made by `patagia train` (examples/README.md):
# (creature, brain, mean distance recorded there and in benchmarks/RESULTS.md).
EXAMPLE_COURSE_BRAINS = [
    ("energy_slow_seed1.json", "energy_slow_seed1_course_brain.json", 5.45),
    ("default_seed12.json", "default_seed12_course_brain.json", 4.07),
    ("default_seed12_w15.json", "default_seed12_w15_course_brain.json", 4.85),
    ("default_seed13_w15.json", "default_seed13_w15_course_brain.json", 3.90),
]


@pytest.mark.parametrize("creature,brain,recorded", EXAMPLE_COURSE_BRAINS)
def test_example_course_brains_fly_the_course_as_recorded(creature, brain, recorded):
    """The documented `simulate` command of each example course brain (no --set:
    the brain carries the config it was trained with) still completes the course
    within 1 m of the mean distance examples/README.md and benchmarks/RESULTS.md
    give (on this machine: to the digit). A change to the physics or the brain
    that breaks the flight fails here: train the brain again and record the new
    figure. The 1 m allow for another CPU's libm (docs/model.md, "Reproducibility")."""
    done = subprocess.run(
        [sys.executable, "-m", "patagia.cli", "simulate", str(EXAMPLES / creature),
         "--brain", str(EXAMPLES / brain), "--path", "course", "--json"],
        capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    m = json.loads(done.stdout)
    assert m["completion"] >= 0.99 and not m["heading_failure"]
    assert m["end_reason"] == "path_end"
    assert abs(m["mean_path_distance"] - recorded) < 1.0


# The random-path brain kept in examples/ (examples/README.md): (creature, brain,
# held-out paths completed, their mean distance), as benchmarks/RESULTS.md gives.
EXAMPLE_RANDOM_PATH_BRAINS = [
    ("default_seed13_w15.json", "default_seed13_w15_random2_brain.json", 20, 3.36),
    ("energy_slow_seed1.json", "energy_slow_seed1_random2_brain.json", 19, 2.67),
]


@pytest.mark.parametrize("creature,brain,completed,recorded", EXAMPLE_RANDOM_PATH_BRAINS)
def test_example_random_path_brains_fly_the_held_out_paths_as_recorded(creature, brain,
                                                                      completed, recorded):
    """The 20 held-out random paths (paths.held_out_path, which no training draws),
    flown as experiments/held_out.py and `simulate` fly them: the brain's own config,
    ending at each path's end. The same count completed, and their mean distance
    within 1 m of the record (another CPU's libm, docs/model.md, "Reproducibility")."""
    source = str(EXAMPLES / brain)
    cfg = brain_config(source, Config())
    assert cfg is not None  # the brain carries the config it was trained with
    b = load_brain(source, cfg)
    assert b.genome.to_dict() == Genome.load(EXAMPLES / creature).to_dict()
    c = develop(b.genome, cfg)
    glide = cfg.stage2.path_glide_ratio
    metrics = [fly_one(c, cfg, None, b, held_out_path(i, 0.5, glide)).result.path_metrics()
               for i in range(20)]
    done = [m["mean_path_distance"] for m in metrics if m["completion"] >= FOLLOWED]
    assert len(done) == completed
    assert abs(sum(done) / len(done) - recorded) < 1.0


def test_the_flapper_flaps_and_sinks_half_as_fast_as_its_locked_glide():
    """examples/flapper.json with examples/flapper.toml (examples/README.md): a
    stroke of at least 30° at a Strouhal number of 0.2-0.4 within 200 W/kg,
    aloft 100 s and sinking at most half as fast as its own wings locked, at
    flapper.toml's 0.0025 s substep (at 0.005 s it rolls off after a minute).
    As recorded: 1.67 against 3.73 m/s at 186 W/kg."""
    from patagia.model.config import preset
    from patagia.model.genome import locked_wings
    from patagia.sim import metrics

    cfg = Config.load(EXAMPLES / "flapper.toml", preset("patagia", "simulate"))
    assert cfg.sim.controller == "fourier" and cfg.servo.elastic == 1.0
    genome = Genome.load(EXAMPLES / "flapper.json", cfg.genome)
    got = {}
    for name, g in (("gait", genome), ("locked", locked_wings(genome))):
        creature = develop(g, cfg)
        flight = fly_one(creature, cfg, steps=2000)  # 100 s
        assert flight.result.end_reason == "timeout"
        got[name] = metrics.flight_metrics(creature, flight) | {
            "power": flight.result.mean_power_per_kg}
    gait, locked = got["gait"], got["locked"]
    assert gait["stroke_amplitude_deg"] >= 30.0 and 0.2 <= gait["strouhal"] <= 0.4
    assert gait["power"] <= 200.0
    assert cfg.sim.substep == 0.0025
    assert gait["steady_sink_rate"] == pytest.approx(1.67, rel=0.03)
    assert gait["power"] == pytest.approx(186.1, rel=0.03)
    assert locked["steady_sink_rate"] == pytest.approx(3.73, rel=0.03)
    assert gait["steady_sink_rate"] <= 0.5 * locked["steady_sink_rate"]
