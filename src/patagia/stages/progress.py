"""How a run is going, for both stage drivers: a live rich progress bar on a
terminal (stderr), one line per finished generation otherwise (a log file, a
cluster job), nothing when disabled. The work is counted in flights."""

from __future__ import annotations

import sys
import time
from typing import Any


class Progress:
    """Progress of `generations` generations, `total` flights in all, of which
    `done` were flown before this process started (a resumed run). Use it as a
    context manager; `stage` names the run in every line."""

    def __init__(self, stage: str, generations: int, total: int, enabled: bool,
                 done: int = 0) -> None:
        from rich.console import Console

        self.stage, self.generations, self.enabled = stage, generations, enabled
        self.console = Console(stderr=True)
        self.t0 = time.perf_counter()
        self.flown = 0  # flights flown by this process
        self.bar: Any = None
        if enabled and self.console.is_terminal:
            from rich.progress import BarColumn, MofNCompleteColumn, TextColumn, TimeRemainingColumn
            from rich.progress import Progress as Bar
            from rich.table import Column

            head = f"{stage} gen {self._generation(generations - 1)}"  # the widest it gets
            self.bar = Bar(
                TextColumn(f"{stage} gen {{task.fields[gen]}}",
                           table_column=Column(no_wrap=True, min_width=len(head))),
                BarColumn(bar_width=20),
                MofNCompleteColumn(), TextColumn("ETA"), TimeRemainingColumn(),
                TextColumn("{task.fields[rate]} flights/s {task.fields[summary]}"),
                console=self.console, transient=False)
            self.task = self.bar.add_task(stage, total=total, completed=done, gen="-",
                                          summary="", rate="-")

    def __enter__(self) -> Progress:
        if self.bar is not None:
            self.bar.start()
        return self

    def __exit__(self, *exc: object) -> None:
        if self.bar is not None:
            self.bar.stop()

    def _generation(self, number: int) -> str:
        return f"{number}/{self.generations - 1}"

    def rate(self) -> str:
        """Flights per second flown by this process, as shown."""
        dt = time.perf_counter() - self.t0
        return f"{self.flown / dt:.1f}" if dt > 0 and self.flown else "-"

    def advance(self, flights: int, generation: int) -> None:
        """`flights` more flights of `generation` flown."""
        self.flown += flights
        if self.bar is not None:
            self.bar.update(self.task, advance=flights, rate=self.rate(),
                            gen=self._generation(generation))

    def generation_done(self, generation: int, summary: str, seconds: float) -> None:
        """`generation` is finished: `summary` is what to show of it."""
        if self.bar is not None:
            self.bar.update(self.task, summary=summary)
        elif self.enabled:
            print(f"{self.stage} gen {self._generation(generation)} {summary} {seconds:.1f} s "
                  f"{self.rate()} flights/s", file=sys.stderr, flush=True)
