"""The run machinery: specs to outcomes, ``jobs`` at a time in worker processes.

A runner (by default :func:`~qpwipe.apps.study.worker.run_spec`) turns one
:class:`~qpwipe.apps.study.specs.RunSpec` into its :class:`~qpwipe.apps.study.specs.RunOutcome`
and never raises; a worker that dies, or an outcome that does not pickle, gives a ``failed``
outcome. One progress line goes out per finished run.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Sequence
from concurrent.futures import Future, ProcessPoolExecutor
from concurrent.futures import wait as _wait_futures
from typing import TextIO

from qpwipe.apps.study.specs import RunOutcome, RunSpec
from qpwipe.apps.study.worker import run_spec


class _Progress:
    """Progress over the runs, to ``stream``: one line per finished run and, when the stream
    is a terminal (or forced, :func:`qpwipe.apps.progress.progress_enabled`), a bar with the
    runs done, the elapsed time and an ETA under those lines."""

    def __init__(self, total: int, stream: TextIO | None) -> None:
        from qpwipe.apps.progress import progress_bar, progress_enabled

        self.total = total
        self.done = 0
        self.stream = stream
        self.start = time.perf_counter()
        self.bar = None
        if stream is not None and progress_enabled(None, stream):
            self.bar = progress_bar(total, True, "runs", unit="run", stream=stream,
                                    every_update=True)

    def say(self, text: str) -> None:
        if self.stream is None:
            return
        if self.bar is not None:
            self.bar.write(text, file=self.stream)
            return
        self.stream.write(text + "\n")
        self.stream.flush()

    def tick(self) -> None:
        """Redraw the bar (its elapsed time) while runs go on."""
        if self.bar is not None:
            self.bar.refresh()

    def finished(self, outcome: RunOutcome) -> None:
        self.done += 1
        width = 20
        filled = round(width * self.done / max(self.total, 1))
        bar = "#" * filled + "." * (width - filled)
        rms = outcome.metrics.get("tracking_rms_mm")
        info = f"rms {rms:.3f} mm" if isinstance(rms, float) else ""
        self.say(f"[{self.done}/{self.total}] {bar} {outcome.spec.label:32s} "
                 f"{outcome.status[:60]:12s} {outcome.wall_s:6.1f} s  {info}  "
                 f"(elapsed {time.perf_counter() - self.start:.0f} s)")
        if self.bar is not None:
            self.bar.update(1)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def run_specs(specs: Sequence[RunSpec], jobs: int | None = None,
              progress: TextIO | None = None,
              runner: Callable[[RunSpec], RunOutcome] = run_spec) -> list[RunOutcome]:
    """Run the specs, ``jobs`` at a time in worker processes; outcomes in the specs' order.

    Args:
        specs: The runs.
        jobs: Worker processes (None: ``os.cpu_count()``); 1 runs them in this process.
        progress: Where the progress lines go (None: silent; the CLI passes stderr).
        runner: The function a worker calls on a spec (a module-level function, picklable).

    Returns:
        One :class:`~qpwipe.apps.study.specs.RunOutcome` per spec. A run that raises, or a
        worker that dies, gives a ``failed`` outcome. Ctrl-C shuts the pool down and re-raises
        (see :func:`qpwipe.apps.study.run.run_study` for a study that keeps what finished).
    """
    slots: list[RunOutcome | None] = [None] * len(specs)
    run_into(specs, jobs, progress, runner, slots)
    return filled_outcomes(specs, slots, "not run: lost")


def filled_outcomes(specs: Sequence[RunSpec], slots: Sequence[RunOutcome | None], why: str
                    ) -> list[RunOutcome]:
    """``slots`` with each empty one (a run that never finished) an outcome of status ``why``."""
    return [o if o is not None else RunOutcome(s, why) for s, o in zip(specs, slots, strict=True)]


def run_into(specs: Sequence[RunSpec], jobs: int | None, progress: TextIO | None,
             runner: Callable[[RunSpec], RunOutcome], slots: list[RunOutcome | None]) -> None:
    """Fill ``slots[i]`` with the outcome of ``specs[i]`` as runs finish (what finished stays
    in ``slots`` when Ctrl-C interrupts)."""
    n_jobs = max(1, min(jobs if jobs is not None else (os.cpu_count() or 1), len(specs) or 1))
    bar = _Progress(len(specs), progress)
    try:
        _run_all(specs, n_jobs, runner, slots, bar)
    finally:
        bar.close()


def _run_all(specs: Sequence[RunSpec], n_jobs: int, runner: Callable[[RunSpec], RunOutcome],
             slots: list[RunOutcome | None], bar: _Progress) -> None:
    bar.say(f"{len(specs)} runs on {n_jobs} worker process(es)")
    if n_jobs == 1:
        for i, spec in enumerate(specs):
            bar.say(f"      running {spec.label} ...")
            outcome = runner(spec)
            slots[i] = outcome
            bar.finished(outcome)
        return
    pool = ProcessPoolExecutor(max_workers=n_jobs)
    try:
        futures: dict[Future[RunOutcome], int] = {
            pool.submit(runner, spec): i for i, spec in enumerate(specs)}
        pending = set(futures)
        while pending:
            done, pending = _wait_futures(pending, timeout=1.0, return_when="FIRST_COMPLETED")
            bar.tick()
            for fut in done:
                i = futures[fut]
                try:
                    outcome = fut.result()
                except Exception as exc:  # the worker died, or the outcome did not pickle
                    outcome = RunOutcome(specs[i], f"failed: {type(exc).__name__}: {exc}")
                slots[i] = outcome
                bar.finished(outcome)
    finally:
        # On Ctrl-C the workers got the signal too; drop what has not started.
        pool.shutdown(wait=True, cancel_futures=True)
