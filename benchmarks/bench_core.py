"""Speed of the C++ episode loop against bare MuJoCo and the Python loop,
thread scaling and batch memory, measured side by side in one run; and the
loop-over-bare ratio of the random and an evolved creature (examples/
energy_seed3.json), film shielding off and on.

    .venv/bin/python benchmarks/bench_core.py [--quick] [--json]
    .venv/bin/python benchmarks/bench_core.py --threads-only [--repeats 10]

Same figures as `patagia bench`; see benchmarks/RESULTS.md. --threads-only
repeats only the 1-vs-2-thread batch (16 episodes of 25 s) and prints every
repeat: on a shared machine the ratio is only meaningful in the repeats where
the process got both cores (cores_2 near 2)."""

from __future__ import annotations

import argparse
import json
import time

from patagia.bench import bench_config, machine, run_bench, thread_scaling


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true", help="smaller measurements (seconds)")
    p.add_argument("--json", action="store_true", help="one JSON object")
    p.add_argument("--threads-only", action="store_true", help="only the thread scaling")
    p.add_argument("--repeats", type=int, default=10, help="repeats for --threads-only")
    args = p.parse_args()
    started = time.strftime("%Y-%m-%d %H:%M:%S UTC", time.gmtime())
    t = time.perf_counter()
    if args.threads_only:
        report = thread_scaling(bench_config(), repeats=args.repeats)
        report.update(machine())
    else:
        report = run_bench(quick=args.quick)
    report["date"] = started
    report["bench_wall_s"] = round(time.perf_counter() - t, 1)
    if args.json:
        print(json.dumps(report, indent=1))
        return
    for k, v in report.items():
        if k == "creatures":
            for name, row in v.items():
                print(f"{name:>32}: " + "  ".join(
                    f"{field} {x:.4g}" if isinstance(x, float) else f"{field} {x}"
                    for field, x in row.items()))
        elif k == "repeats":
            for i, row in enumerate(v):
                print(f"{'repeat ' + str(i):>32}: " + "  ".join(
                    f"{name} {x:.3g}" for name, x in row.items()))
        else:
            print(f"{k:>32}: {v:.4g}" if isinstance(v, float) else f"{k:>32}: {v}")


if __name__ == "__main__":
    main()
