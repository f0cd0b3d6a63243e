"""`patagia gait` (not in the paper; docs/model.md "Gait search"): CMA-ES over a
kept body's wing gait, judged in free flight, so that it flaps and sinks as
little as it can.

Stage 1's GA evolves body and gait together from random genomes; with the
research options that let a stroke pay (servo.elastic, the Fourier
controller) it found no flapper, and started from one it improved nothing
(benchmarks/RESULTS.md). This search keeps the body and moves only the gait
of model/gait.py (with the research option `gait.shape`, each wing segment's
length and neutral sweep too): each candidate is flown `gait.steps` control steps from
sim.speed and costs `model.gait.cost`: the steady sink plus penalties for
power above a budget and a Strouhal number and a root stroke below their
minimums (a flight that does not last: `model.gait.FAILED`). Lower is better; the start gait
(`model.gait.start`) stands as the best until a candidate beats it.

Every finished generation is checkpointed with CMA-ES's state, so
`patagia gait --resume` continues a killed run exactly; the flights of a
generation go on `workers` threads of the C++ loop and the result does not
depend on how many. At the end the run keeps the best genome (best.json, best.xml) and
report.json: the best gait's flight metrics beside its own wings locked
(`genome.locked_wings`)."""

from __future__ import annotations

import json
import statistics
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from ..files import parse_json
from ..model import gait
from ..model.config import Config, ConfigError
from ..model.genome import Genome, GenomeError, locked_wings
from ..runs import RunDir, RunDirError, write_atomic
from ..search.cmaes import CMAES
from ..search.optimizer import best_index
from ..sim import metrics
from ..sim.develop import develop, export_mjcf
from ..sim.flight import fly_many
from .progress import Progress

STAGE = "gait"
HISTORY_COLUMNS = ["generation", "best", "mean", "median", "failures", "best_sink",
                   "best_power", "best_strouhal", "best_stroke", "seconds"]
# keys `--set` may change on --resume (everything else would change the run)
RESUMABLE_KEYS = ("gait.generations",)


def fly_gaits(genomes: list[Genome], cfg: Config, workers: int = 1
              ) -> list[dict[str, Any] | None]:
    """Each genome flown `gait.steps` control steps on `workers` threads of the
    C++ loop: its flight metrics with the servo power, how it ended and its
    time aloft (None: MuJoCo could not fly it); the same whatever `workers`."""
    creatures = [develop(g, cfg) for g in genomes]
    out = []
    for c, f in zip(creatures, fly_many(creatures, cfg, cfg.gait.steps, workers), strict=True):
        if f is None:
            out.append(None)
            continue
        r = f.result
        out.append(metrics.flight_metrics(c, f) | {
            "power_per_kg": r.mean_power_per_kg, "end": r.end_reason,
            "time_aloft": r.time_aloft})
    return out


def fly_gait(genome: Genome, cfg: Config) -> dict[str, Any] | None:
    """`fly_gaits` of one genome."""
    return fly_gaits([genome], cfg)[0]


def gait_genome(body: Genome, x: np.ndarray, cfg: Config) -> Genome:
    """`body` with the gait of vector `x` (model/gait.py), and its shape under
    `gait.shape`."""
    shape = ({"length": cfg.genome.segment_length, "psi": cfg.genome.psi}
             if cfg.gait.shape else None)
    d = gait.apply(body.to_dict(), x, cfg.gait.points, cfg.genome.cycle, shape)
    return Genome.from_dict(d, cfg.genome)


def vector_size(body: Genome, cfg: Config) -> int:
    """The length of the search's vectors for `body` under `cfg`."""
    return gait.size(cfg.gait.points, len(body.segments) if cfg.gait.shape else 0)


# ------------------------------------------------------------------ driver
def search(cfg: Config, body: Genome | None, out: str | Path, seed: int = 0,
           workers: int = 1, resume: bool = False, overwrite: bool = False,
           progress: bool = False) -> dict[str, Any]:
    """Run (or resume) a gait search for `body` into the run folder `out`;
    returns report.json's content. On resume the folder's config.toml, body
    and start are used (`cfg` only for RESUMABLE_KEYS, `body` not at all)."""
    out = Path(out)
    total = cfg.gait.generations
    if total < 1:
        raise ConfigError(f"gait.generations = {total}: a search needs at least 1")
    if resume:
        run = RunDir.open(out, STAGE, lock=True)  # the folder is ours until run.unlock()
        body, x0 = _read_start(out, cfg)
        doc, warnings = run.resume_checkpoint(STAGE)
        for w in warnings:
            print(f"patagia: warning: {w}; using the previous checkpoint", file=sys.stderr)
        for name in ("best.json", "best.xml", "report.json"):  # the old result no longer stands
            (out / name).unlink(missing_ok=True)
    else:
        if body is None:
            raise ValueError("a new gait search needs a body")
        x0 = gait.start(body.to_dict(), cfg.gait.points, cfg.gait.shape)
        gait_genome(body, x0, cfg)  # refuse a body the gait cannot be put on, before `out`
        run = RunDir.create(out, STAGE, seed, overwrite=overwrite, lock=True)
        write_atomic(out / "gait.json", json.dumps(
            {"body": body.to_dict(), "points": cfg.gait.points, "start": x0.tolist()},
            indent=1) + "\n")
        doc = None
    write_atomic(out / "config.toml", cfg.dumps())
    opt = CMAES(x0, cfg.gait.sigma, cfg.gait.population, seed)
    if doc is None:  # the start stands as the best until a candidate beats it
        generation, history = 0, []
        best_x, best_f = x0, gait.cost(fly_gait(gait_genome(body, x0, cfg), cfg), cfg.gait)
    else:
        generation, history, best_x, best_f = _restore(doc, opt, out)
        if generation > total:
            raise ConfigError(f"gait.generations = {total}: the run in {out} already has "
                              f"{generation} generations")
    population = cfg.gait.population
    with Progress("gait", total, total * population, enabled=progress,
                  done=generation * population) as bar:
        while generation < total:
            t0 = time.perf_counter()
            xs = opt.ask()
            genomes = [gait_genome(body, x, cfg) for x in xs]
            flown = fly_gaits(genomes, cfg, workers)
            bar.advance(len(xs), generation)
            fs = [gait.cost(f, cfg.gait) for f in flown]
            i = best_index(fs)
            opt.tell(xs, fs)
            if fs[i] < best_f:
                best_x, best_f = xs[i], fs[i]
            history.append(_row(generation, fs, flown[i], time.perf_counter() - t0))
            genomes[i].save(run.generation_path(generation))
            generation += 1
            run.write_history(HISTORY_COLUMNS, history)
            run.write_checkpoint(STAGE, {
                "generation": generation, "history": history, "optimizer": opt.state(),
                "best_x": [float(v) for v in best_x], "best_f": best_f})
            bar.generation_done(generation - 1, _summary(history[-1], best_f),
                                history[-1]["seconds"])
    best = gait_genome(body, best_x, cfg)
    flown = fly_gaits([best, locked_wings(best)], cfg, workers)
    report = {"cost": best_f, "generations": generation, "gait": flown[0],
              "locked": flown[1], "sink_ratio": _ratio(flown)}
    best.save(out / "best.json")
    write_atomic(out / "best.xml", export_mjcf(best, cfg))
    write_atomic(out / "report.json", json.dumps(report, indent=1, allow_nan=False) + "\n")
    run.unlock()
    return report


def _ratio(flown: list[dict[str, Any] | None]) -> float | None:
    """The gait's steady sink over its locked wings' (None: either did not glide)."""
    sinks = [None if f is None or f["end"] != "timeout" else f["steady_sink_rate"]
             for f in flown]
    if sinks[0] is None or not sinks[1]:
        return None
    return sinks[0] / sinks[1]


def _row(generation: int, fs: list[float], best: dict[str, Any] | None, seconds: float
         ) -> dict[str, Any]:
    """A history row (a figure of a best that failed: None, an empty CSV cell)."""
    f = best if min(fs) < gait.FAILED and best is not None else {}
    return {"generation": generation, "best": min(fs), "mean": statistics.fmean(fs),
            "median": statistics.median(fs), "failures": sum(c >= gait.FAILED for c in fs),
            "best_sink": f.get("steady_sink_rate"), "best_power": f.get("power_per_kg"),
            "best_strouhal": f.get("strouhal"), "best_stroke": f.get("stroke_amplitude_deg"),
            "seconds": round(seconds, 3)}


def _summary(row: dict[str, Any], best_f: float) -> str:
    if row["best"] >= gait.FAILED:
        return f"best {row['best']:.4g} (every flight failed), so far {best_f:.4g}"
    return (f"best {row['best']:.4g} (sink {row['best_sink']:.3g} m/s, "
            f"{row['best_power']:.0f} W/kg, St {row['best_strouhal'] or 0:.2f}, "
            f"stroke {row['best_stroke']:.0f}°), so far {best_f:.4g}")


def _read_start(out: Path, cfg: Config) -> tuple[Genome, np.ndarray]:
    """gait.json of a run folder: its body and the start vector."""
    path = out / "gait.json"
    if not path.exists():
        raise RunDirError(f"{out} has no gait.json: not a gait search's run folder")
    doc = parse_json(path.read_text(), str(path), RunDirError)
    try:
        body = Genome.from_dict(doc["body"], cfg.genome)
        x0 = np.array(doc["start"], dtype=np.float64)
    except (KeyError, TypeError, ValueError, GenomeError) as e:
        raise RunDirError(f"{path}: not a gait search's start: {e}") from None
    if x0.shape != (vector_size(body, cfg),):
        raise RunDirError(f"{path}: start has {x0.size} values, expected "
                          f"{vector_size(body, cfg)}")
    return body, x0


def _restore(doc: dict[str, Any], opt: CMAES, out: Path
             ) -> tuple[int, list[dict[str, Any]], np.ndarray, float]:
    try:
        opt.restore(doc["optimizer"])
        generation = int(doc["generation"])
        history = list(doc["history"])
        best_x = np.array(doc["best_x"], dtype=np.float64)
        best_f = float(doc["best_f"])
    except (KeyError, TypeError, ValueError) as e:
        raise RunDirError(f"{out / 'checkpoint.json'}: not a gait search's checkpoint: "
                          f"{e}") from None
    if len(history) != generation or best_x.shape != opt.best[0].shape:
        raise RunDirError(f"{out / 'checkpoint.json'}: its history or best does not fit "
                          "its generation")
    return generation, history, best_x, best_f
