"""The fuzz suite's long run: tests/test_fuzz.py's command-line cases (the CLI's
numeric flags, damaged run-folder files; tests/support/fuzzing.py) with a large
number of cases, each driven through `patagia.cli.main` in this process.
Prints every failure as it comes (one line) and at the end "N cases, F failures".

    python experiments/fuzz_long.py --cases 10000 [--seed 0] [--flags-share 0.5] [--skip-slow]

Exit status 1 when any case failed."""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))
from support.fuzzing import (  # noqa: E402
    FLAG_CASES,
    Failure,
    check,
    damaged_run,
    tiny_runs,
    workspace,
)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--cases", type=int, default=10000, help="cases in all (default 10000)")
    ap.add_argument("--seed", type=int, default=0, help="hypothesis's seed (default 0)")
    ap.add_argument("--flags-share", type=float, default=0.5,
                    help="share of the cases asked of the numeric flags (default 0.5; a flag "
                    "of few values takes fewer; damaged run-folder files make up the rest)")
    ap.add_argument("--skip-slow", action="store_true",
                    help="leave out the flags whose every case renders (render --width, "
                    "--frame, --every, --fps)")
    args = ap.parse_args()
    os.environ.setdefault("MPLBACKEND", "Agg")
    cases = [c for c in FLAG_CASES if not (args.skip_slow and c.slow)]
    n_flags = round(args.cases * args.flags_share)
    counts = {"cases": 0, "failures": 0}
    t0 = time.perf_counter()

    def one(argv_of) -> None:
        counts["cases"] += 1
        try:
            argv_of()
        except Failure as e:  # keep going: count it, print it, and let hypothesis go on
            counts["failures"] += 1
            print(f"FAIL {str(e).splitlines()[0][:400]}", flush=True)
        if counts["cases"] % 500 == 0:
            print(f"{counts['cases']} cases, {counts['failures']} failures "
                  f"({time.perf_counter() - t0:.0f} s)", flush=True)

    with tempfile.TemporaryDirectory() as d:
        (Path(d) / "flags").mkdir()
        work = workspace(Path(d) / "flags")
        # the flags of few values first: what hypothesis cannot spend on them (it stops
        # when it has tried them all) goes to the flags after them
        cases.sort(key=lambda c: not c.few)
        for k, case in enumerate(cases):
            n = (n_flags - counts["cases"]) // (len(cases) - k)
            if n > 0:
                _seeded(_flag_test(case, n, work, one), args.seed)()
        (Path(d) / "runs").mkdir()
        runs = tiny_runs(Path(d) / "runs")
        # a flag whose values are few stops when hypothesis has tried them all: the
        # damaged files (no end to them) make up the rest of --cases
        flag_cases = counts["cases"]
        n_files = args.cases - flag_cases

        if n_files > 0:
            @settings(max_examples=n_files, deadline=None, database=None,
                      suppress_health_check=list(HealthCheck))
            @given(data=st.data())
            def files(data: st.DataObject) -> None:
                argv = data.draw(damaged_run(runs, Path(d) / "damaged"))
                one(lambda: check(argv))

            _seeded(files, args.seed)()
    print(f"{counts['cases']} cases, {counts['failures']} failures "
          f"({flag_cases} numeric-flag cases, {counts['cases'] - flag_cases} damaged-file "
          f"cases; {time.perf_counter() - t0:.0f} s)")
    return 1 if counts["failures"] else 0


def _flag_test(case, n: int, work: Path, one):
    @settings(max_examples=n, deadline=None, database=None,
              suppress_health_check=list(HealthCheck))
    @given(value=case.values)
    def flags(value: str) -> None:
        one(lambda: check(case.argv(work, value)))

    return flags


def _seeded(test, seed: int):
    from hypothesis import seed as hypothesis_seed

    return hypothesis_seed(seed)(test)


if __name__ == "__main__":
    sys.exit(main())
