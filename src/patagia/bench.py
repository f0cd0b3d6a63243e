"""`patagia bench`: the C++ episode loop timed side by side, in one run, against
bare MuJoCo stepping and the Python loop (pyloop), its thread scaling and the
memory of a 200-creature batch, with the machine it ran on."""

from __future__ import annotations

import json
import os
import platform
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from . import _core
from .model.config import Config
from .model.genome import Genome, random_genome
from .sim import pyloop
from .sim.develop import Creature, develop
from .sim.episode import episode_settings, fly

# The representative creature: 7 segments a wing, 15 bodies, 28 servos.
GENOME_SEED = 0
SEGMENTS = 7
# An evolved creature beside it: 10 segments a wing (the most the genome
# allows), 21 bodies, 40 servos, bred by stage 1 with the energy term.
EVOLVED = Path(__file__).resolve().parents[2] / "examples" / "energy_seed3.json"
# Bench flights start this high so that every one lasts its full length
# (the cost per substep does not depend on altitude; no contacts).
ALTITUDE = 1.0e5

TARGETS = {"full_over_bare": ("<=", 1.25), "cpp_over_python": (">=", 3.0),
           "threads2_over_1": (">=", 1.8), "peak_memory_mb_200": ("<", 1024.0)}


@dataclass(frozen=True)
class Sizes:
    """How much each measurement runs (quick: for the tests; full: for RESULTS.md)."""

    repeats: int        # interleaved repeats of the per-substep timings
    full_steps: int     # control steps of each timed C++ episode
    bare_substeps: int  # substeps of each bare-MuJoCo rollout
    python_steps: int   # control steps of each Python-loop episode
    batch: int          # episodes in the thread-scaling batch
    batch_steps: int    # control steps of each episode in that batch
    batch_repeats: int
    memory_steps: int   # control steps of the 200-creature memory batch


QUICK = Sizes(repeats=3, full_steps=100, bare_substeps=1000, python_steps=10, batch=4,
              batch_steps=100, batch_repeats=1, memory_steps=5)
FULL = Sizes(repeats=15, full_steps=500, bare_substeps=5000, python_steps=200, batch=16,
             batch_steps=500, batch_repeats=5, memory_steps=500)


def bench_config() -> Config:
    cfg = Config()
    cfg.sim.altitude = ALTITUDE
    return cfg


def representative(cfg: Config) -> Creature:
    return develop(random_genome(np.random.default_rng(GENOME_SEED), cfg.genome,
                                 segments=SEGMENTS), cfg)


def evolved(cfg: Config) -> Creature:
    return develop(Genome.from_dict(json.loads(EVOLVED.read_text())), cfg)


def loop_over_bare(creature: Creature, cfg: Config, steps: int, bare_substeps: int,
                   repeats: int) -> dict[str, object]:
    """The headline ratio for one creature: the whole C++ episode loop against
    bare mj_step replaying that episode's own ctrl and xfrc_applied
    (`_core.bare_steps`), per substep, best of interleaved repeats (wall clock)."""
    settings = episode_settings(cfg, steps=steps)
    ended = fly([creature], settings)[0].end_reason
    n = steps * cfg.sim.substeps
    bare, full = [], []
    for _ in range(repeats):
        bare.append(_core.bare_steps(creature.core, settings, bare_substeps) / bare_substeps)
        full.append(_timed(lambda: fly([creature], settings))[0] / n)
    m = creature.model
    return {"bodies": m.nbody - 1, "servos": m.nu,
            "aero_patches": len(creature.core.film_patches["area"]) + 2,
            "film_shielding": cfg.aero.film_shielding, "ends": ended,
            "bare_us_per_substep": min(bare) * 1e6, "full_us_per_substep": min(full) * 1e6,
            "full_over_bare": min(full) / min(bare)}


def creatures_loop_over_bare(sz: Sizes) -> dict[str, dict[str, object]]:
    """loop_over_bare of the random and the evolved creature, film shielding
    off (the default physics) and on."""
    out: dict[str, dict[str, object]] = {}
    for name, make in ((f"random_seed{GENOME_SEED}_{SEGMENTS}", representative),
                       ("energy_seed3", evolved)):
        for shielding in (False, True):
            cfg = bench_config()
            cfg.aero.film_shielding = shielding
            key = name + ("_shielded" if shielding else "")
            out[key] = loop_over_bare(make(cfg), cfg, sz.full_steps, sz.bare_substeps,
                                      sz.repeats)
    return out


def _timed(fn: Callable[[], object], process: bool = False) -> tuple[float, float]:
    """(wall seconds, CPU seconds) of fn(): CPU of this thread, or of the whole
    process (all threads) when `process`."""
    clock = time.process_time if process else time.thread_time
    w, c = time.perf_counter(), clock()
    fn()
    return time.perf_counter() - w, clock() - c


def _start_state(creature: Creature, cfg: Config) -> tuple[mujoco.MjData, np.ndarray]:
    m = creature.model
    d = mujoco.MjData(m)
    d.qpos[2], d.qvel[0], d.qvel[3] = cfg.sim.altitude, cfg.sim.speed, cfg.sim.roll_rate
    state = np.zeros((1, mujoco.mj_stateSize(m, _STATE)))
    mujoco.mj_getState(m, d, state[0], _STATE)
    return d, state


_STATE = mujoco.mjtState.mjSTATE_FULLPHYSICS
_INPUTS = mujoco.mjtState.mjSTATE_CTRL | mujoco.mjtState.mjSTATE_XFRC_APPLIED


def flight_inputs(creature: Creature, cfg: Config, substeps: int) -> np.ndarray:
    """(substeps, nu + 6 nbody) ctrl and xfrc_applied of each substep of the
    flight, from the Python loop (the C++ loop's twin)."""
    inputs: list[np.ndarray] = []
    steps = -(-substeps // cfg.sim.substeps)
    pyloop.run_episode(creature, episode_settings(cfg, steps=steps), inputs=inputs)
    if len(inputs) < substeps:
        raise RuntimeError("bench flight ended early; pick another seed")
    return np.array(inputs[:substeps])


def _bare_rollout(creature: Creature, cfg: Config, inputs: np.ndarray | None,
                  substeps: int) -> Callable[[], object]:
    """mj_step `substeps` times inside MuJoCo's C rollout (no Python per step)
    from the episode's start state, either replaying `inputs` (the servo
    controls and aero forces of the real flight, open loop) or at rest (zero
    controls, no applied forces)."""
    from mujoco import rollout

    m = creature.model
    d, state0 = _start_state(creature, cfg)
    if inputs is None:
        control, spec = np.zeros((1, substeps, m.nu)), mujoco.mjtState.mjSTATE_CTRL
    else:
        control, spec = inputs[None, :substeps], _INPUTS
    out = np.zeros((1, substeps, state0.shape[1]))
    runner = rollout.Rollout(nthread=0)

    def run() -> None:
        runner.rollout(m, d, state0, control, control_spec=int(spec), state=out)
    return run


def _rollout_batch(creature: Creature, cfg: Config, inputs: np.ndarray, batch: int,
                   threads: int) -> Callable[[], object]:
    """`batch` replays of the flight in MuJoCo's own thread pool (a reference
    for what two threads give on this machine)."""
    from mujoco import rollout

    m = creature.model
    datas = [mujoco.MjData(m) for _ in range(max(1, threads))]
    _, state0 = _start_state(creature, cfg)
    n = inputs.shape[0]
    control = np.ascontiguousarray(np.broadcast_to(inputs, (batch, *inputs.shape)))
    states = np.repeat(state0, batch, axis=0)
    out = np.zeros((batch, n, state0.shape[1]))
    runner = rollout.Rollout(nthread=threads if threads > 1 else 0)

    def run() -> None:
        runner.rollout([m] * batch, datas, states, control, control_spec=int(_INPUTS),
                       state=out, chunk_size=1)
    return run


def _bare_python(creature: Creature, cfg: Config, substeps: int) -> Callable[[], object]:
    m = creature.model
    d = mujoco.MjData(m)

    def run() -> None:
        mujoco.mj_resetData(m, d)
        d.qpos[2], d.qvel[0], d.qvel[3] = cfg.sim.altitude, cfg.sim.speed, cfg.sim.roll_rate
        step = mujoco.mj_step
        for _ in range(substeps):
            step(m, d)
    return run


def _python_call_overhead(substeps: int) -> float:
    """Seconds of a Python for-loop calling a C function `substeps` times."""
    noop = mujoco.mju_zero
    buf = np.zeros(1)
    t = time.perf_counter()
    for _ in range(substeps):
        noop(buf)
    return time.perf_counter() - t


def cpu_model() -> str:
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def machine() -> dict[str, object]:
    try:
        usable = len(os.sched_getaffinity(0))
    except AttributeError:
        usable = os.cpu_count() or 1
    return {"cpu": cpu_model(), "cores": os.cpu_count() or 1, "cores_usable": usable,
            "python": platform.python_version(), "mujoco": mujoco.__version__,
            "numpy": np.__version__, "platform": platform.platform(),
            "load_average_1min": round(os.getloadavg()[0], 2)}


def _status_kb(field: str) -> int:
    """A kB figure of /proc/self/status: VmRSS (resident now) or VmHWM (peak).
    VmHWM, unlike getrusage's ru_maxrss, starts afresh at exec: ru_maxrss of a
    child also counts the parent's resident set at fork."""
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith(field + ":"):
                return int(line.split()[1])
    raise RuntimeError(f"no {field} in /proc/self/status")


def _memory_probe(steps: int, count: int = 200) -> None:
    """Child process: develop `count` creatures and fly them in one batch;
    prints the resident-set growth over the state before development."""
    cfg = bench_config()
    s = episode_settings(cfg, steps=steps)
    rng = np.random.default_rng(1)
    before = _status_kb("VmRSS")
    creatures = [develop(random_genome(rng, cfg.genome), cfg) for _ in range(count)]
    developed = _status_kb("VmRSS")
    results = fly(creatures, s, threads=2)
    peak = _status_kb("VmHWM")
    print(json.dumps({"before_kb": before, "developed_kb": developed, "peak_kb": peak,
                      "flown": len(results), "bodies": sum(c.model.nbody - 1 for c in creatures)}))


def _memory(steps: int) -> dict[str, float]:
    code = f"from patagia.bench import _memory_probe; _memory_probe({steps})"
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          check=True)
    r = json.loads(done.stdout.strip().splitlines()[-1])
    return {"peak_memory_mb_200": (r["peak_kb"] - r["before_kb"]) / 1024.0,
            "memory_mb_200_developed": (r["developed_kb"] - r["before_kb"]) / 1024.0}


def run_bench(quick: bool = False) -> dict[str, object]:
    """Every figure of benchmarks/RESULTS.md. Each timing is the best of
    interleaved repeats, by wall clock and by the CPU time of the calling
    thread (the CPU figures ignore time lost to other processes' load)."""
    sz = QUICK if quick else FULL
    cfg = bench_config()
    creature = representative(cfg)
    nsub = cfg.sim.substeps
    settings = episode_settings(cfg, steps=sz.full_steps)
    no_aero = episode_settings(cfg, steps=sz.full_steps, aero=False)
    py_settings = episode_settings(cfg, steps=sz.python_steps)
    plan = pyloop.plan(creature)
    load_before = os.getloadavg()[0]
    check = fly([creature], settings)[0]
    if check.end_reason != "timeout":
        raise RuntimeError(f"bench creature ended early ({check.end_reason}); pick another seed")
    inputs = flight_inputs(creature, cfg, max(sz.bare_substeps, sz.batch_steps * nsub))

    per_substep: dict[str, tuple[Callable[[], object], int]] = {
        "replay": (_bare_rollout(creature, cfg, inputs, sz.bare_substeps), sz.bare_substeps),
        "rest": (_bare_rollout(creature, cfg, None, sz.bare_substeps), sz.bare_substeps),
        "bare_py": (_bare_python(creature, cfg, sz.bare_substeps), sz.bare_substeps),
        "full": (lambda: fly([creature], settings), sz.full_steps * nsub),
        "no_aero": (lambda: fly([creature], no_aero), sz.full_steps * nsub),
        "python": (lambda: pyloop.run_episode(creature, py_settings, plan),
                   sz.python_steps * nsub),
    }
    wall: dict[str, list[float]] = {k: [] for k in (*per_substep, "bare", "call")}
    cpu: dict[str, list[float]] = {k: [] for k in per_substep}
    for _ in range(sz.repeats):  # interleaved, so slow spells of the machine hit all alike
        wall["bare"].append(_core.bare_steps(creature.core, settings, sz.bare_substeps)
                            / sz.bare_substeps)
        wall["call"].append(_python_call_overhead(sz.bare_substeps) / sz.bare_substeps)
        for name, (fn, n) in per_substep.items():
            w, c = _timed(fn)
            wall[name].append(w / n)
            cpu[name].append(c / n)
    best = {k: min(v) * 1e6 for k, v in wall.items()}
    best_cpu = {k: min(v) * 1e6 for k, v in cpu.items()}

    threads = thread_scaling(cfg, sz.batch, sz.batch_steps, sz.batch_repeats)
    batch_inputs = inputs[:sz.batch_steps * nsub]
    ro = {n: _rollout_batch(creature, cfg, batch_inputs, sz.batch, n) for n in (1, 2)}
    rw: dict[int, list[float]] = {1: [], 2: []}
    for _ in range(sz.batch_repeats):
        for n, fn in ro.items():
            rw[n].append(_timed(fn)[0])
    full_length = cfg.fitness.steps  # 500 control steps: 25 s flights
    m = creature.model

    report: dict[str, object] = {
        "mode": "quick" if quick else "full",
        "creature": f"random_genome(seed={GENOME_SEED}, segments={SEGMENTS}): "
                    f"{m.nbody - 1} bodies, {m.nv} dofs, {m.nu} servos, "
                    f"{len(plan.patches.area)} aero patches, start altitude {ALTITUDE:g} m",
        "timing": f"best of {sz.repeats} interleaved repeats; wall clock, and *_cpu: CPU time "
                  "of the calling thread",
        "bare_method": "_core.bare_steps: mj_step in C++ replaying the ctrl and xfrc_applied "
                       "of the creature's own C++ episode; *_cpu and bare_rollout: "
                       "mujoco.rollout replaying the Python loop's ctrl and xfrc_applied",
        "bare_us_per_substep": best["bare"],
        "bare_rollout_us_per_substep": best["replay"],
        "bare_at_rest_us_per_substep": best["rest"],
        "bare_python_loop_us_per_substep": best["bare_py"],
        "python_call_overhead_us": best["call"],
        "full_us_per_substep": best["full"],
        "full_no_aero_us_per_substep": best["no_aero"],
        "aero_us_per_substep": best["full"] - best["no_aero"],
        "full_over_bare": best["full"] / best["bare"],
        "python_us_per_substep": best["python"],
        "cpp_over_python": best["python"] / best["full"],
        "bare_cpu_us_per_substep": best_cpu["replay"],
        "bare_at_rest_cpu_us_per_substep": best_cpu["rest"],
        "full_cpu_us_per_substep": best_cpu["full"],
        "full_no_aero_cpu_us_per_substep": best_cpu["no_aero"],
        "aero_cpu_us_per_substep": best_cpu["full"] - best_cpu["no_aero"],
        "full_over_bare_cpu": best_cpu["full"] / best_cpu["replay"],
        "python_cpu_us_per_substep": best_cpu["python"],
        "cpp_over_python_cpu": best_cpu["python"] / best_cpu["full"],
        **{k: v for k, v in threads.items() if k != "repeats"},
        "rollout_threads2_over_1": min(rw[1]) / min(rw[2]),
        # 25 s flights: scaled by flight length when quick mode flies shorter ones
        "episodes_per_second": sz.batch / threads["best_2_threads_s"] * sz.batch_steps
        / full_length,
    }
    report["creatures"] = creatures_loop_over_bare(sz)
    report.update(_memory(sz.memory_steps))
    report["memory_batch"] = f"200 random genomes developed and flown for {sz.memory_steps} " \
                             "steps on 2 threads, in a fresh process (RSS growth)"
    info = machine()
    info["load_average_1min_before"] = round(load_before, 2)
    report.update(info)
    report["misses_targets"] = [
        f"{k} {op} {v:g}" for k, (op, v) in TARGETS.items()
        if not _meets(float(report[k]), op, v)]  # type: ignore[arg-type]
    return report


def thread_scaling(cfg: Config, batch: int = 16, steps: int = 500,
                   repeats: int = 5) -> dict[str, object]:
    """`batch` different creatures flown by run_batch on 1 and then 2 threads,
    `repeats` times; wall and process CPU seconds of each run."""
    creatures = [develop(random_genome(np.random.default_rng(100 + i), cfg.genome,
                                       segments=SEGMENTS), cfg) for i in range(batch)]
    settings = episode_settings(cfg, steps=steps)
    rows = []
    for _ in range(repeats):
        w1, c1 = _timed(lambda: fly(creatures, settings, threads=1), process=True)
        w2, c2 = _timed(lambda: fly(creatures, settings, threads=2), process=True)
        # cores: CPU time the process got per wall second on 2 threads (near 2
        # when both cores were free, near 1 when other load took one)
        rows.append({"wall_1": w1, "wall_2": w2, "cpu_1": c1, "cpu_2": c2,
                     "cores_2": c2 / w2, "load": round(os.getloadavg()[0], 2)})
    ended = sorted({r.end_reason for r in fly(creatures, settings, threads=2)})
    best = max(rows, key=lambda r: r["cores_2"])
    return {
        "threads2_over_1": min(r["wall_1"] for r in rows) / min(r["wall_2"] for r in rows),
        "threads2_cores_obtained": best["cores_2"],
        # the same work on 2 threads over 1, in CPU time: above 1 if threading adds work
        "threads2_cpu_over_1": min(r["cpu_2"] for r in rows) / min(r["cpu_1"] for r in rows),
        "best_2_threads_s": min(r["wall_2"] for r in rows),
        "batch": f"{batch} episodes of {steps} steps, best of {repeats}; ends: "
                 f"{', '.join(ended)}",
        "repeats": rows,
    }


def _meets(x: float, op: str, v: float) -> bool:
    return {"<=": x <= v, ">=": x >= v, "<": x < v}[op]
