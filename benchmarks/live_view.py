"""What the live view (``qpwipe wipe --view``) costs the 1 kHz loop it watches.

Runs the same short task paced at 1 kHz (``realtime=True``) without a view, then with the web
view (a child process serving frames on 127.0.0.1), ``--trials`` times each in turn, and
reports per run the loop's compute and period figures (median and 99.9th percentile of the
period [µs], deadline misses, late wakes), the states the feeder thread copied and the frames
the view drew; then the feeder's own copy, timed alone over ``--copies`` calls (µs each, under
the GIL). The machine is shared: compare the runs of one invocation, and read the load average
printed with each.

Usage::

    python benchmarks/live_view.py [--seconds 5] [--trials 2] [--json PATH]

Prints the figures and writes them as JSON. It never asserts a timing.
"""

from __future__ import annotations

import argparse
import json
import os
import time
import urllib.request
from pathlib import Path
from typing import Any

import numpy as np


def one_run(seconds: float, view: bool) -> dict[str, Any]:
    """One paced run of ``seconds`` of robot time, watched or not."""
    from qpwipe.apps.render.live import LiveView
    from qpwipe.apps.scenario import scenario_from_dict
    from qpwipe.apps.wipe.job import run_wipe

    scenario = scenario_from_dict({"run": {"max_duration_s": seconds}})
    load = os.getloadavg()[0]
    live = LiveView("web", port=0).open(scenario) if view else None
    try:
        result = run_wipe(scenario, out_dir=None, realtime=True, figures=False, view=live)
        frames = None
        if live is not None and live.url is not None:
            with urllib.request.urlopen(live.url + "state.json", timeout=10) as reply:
                frames = json.loads(reply.read()).get("frames")
        published = live.published if live is not None else None
    finally:
        if live is not None:
            live.close()
    report = result.loop_report
    if report is None:
        raise RuntimeError("the loop did not run")
    s = report.summary(skip_first=100)

    def pick(stats: dict[str, Any]) -> dict[str, float | None]:
        return {k: None if stats.get(k) is None else round(float(stats[k]), 1)
                for k in ("p50", "p99", "p99.9", "max")}

    return {"view": view, "load_average_1min": round(load, 2), "cycles": int(result.log.n),
            "period_us": pick(s["period_us"]), "lateness_us": pick(s["lateness_us"]),
            "compute_us": pick(s["compute_us"]), "misses": s["misses"],
            "late_wakes": s["late_wakes"], "states_published": published,
            "frames_drawn": frames}


def copy_cost(copies: int) -> dict[str, float]:
    """The feeder's copy of one row into the shared block, timed alone [µs]."""
    from qpwipe.apps.render.live import BLOCK_SLOTS, _Feeder
    from qpwipe.apps.scenario import Scenario
    from qpwipe.apps.wipe.job import make_backend
    from qpwipe.apps.wipe.log import WipeLog
    from qpwipe.behaviours.wiping import Board, WipingBehaviour
    from qpwipe.control.controller import Controller

    scenario = Scenario()
    backend = make_backend(scenario)
    try:
        behaviour = WipingBehaviour(Controller(scenario.robot_model()), Board(), scenario.task)
        log = WipeLog(copies + 10, behaviour)
        ink = getattr(backend, "ink", None)
        block = np.zeros(ink.n_cells) if ink is not None else None
        feeder = _Feeder(np.zeros(BLOCK_SLOTS), block, log, np.array([0.0, 0.0, 1.0]), ink,
                         30.0)
        times = np.empty(copies)
        for k in range(copies):
            log.n = k + 1  # a new row each time, as in a run
            start = time.perf_counter_ns()
            feeder.publish(done=False)
            times[k] = (time.perf_counter_ns() - start) / 1e3
    finally:
        backend.close()
    return {"median_us": round(float(np.median(times)), 2),
            "p99_us": round(float(np.percentile(times, 99)), 2),
            "ink_cells": 0 if block is None else len(block)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n", 1)[0])
    parser.add_argument("--seconds", type=float, default=5.0, help="robot time per run [s]")
    parser.add_argument("--trials", type=int, default=2,
                        help="runs with and without, each (0: only the copy's cost)")
    parser.add_argument("--copies", type=int, default=2000)
    parser.add_argument("--json", default=None, help="write the figures here")
    args = parser.parse_args()
    runs = []
    for _ in range(max(0, args.trials)):
        for view in (False, True):
            r = one_run(args.seconds, view)
            runs.append(r)
            p, late, c = r["period_us"], r["lateness_us"], r["compute_us"]
            print(f"view={'on ' if view else 'off'} cycles {r['cycles']}: period p50 "
                  f"{p['p50']} / p99.9 {p['p99.9']} / max {p['max']} us, lateness p99.9 "
                  f"{late['p99.9']} us, compute p50 {c['p50']} / p99 {c['p99']} us, "
                  f"misses {r['misses']}, "
                  f"late wakes {r['late_wakes']}; states copied {r['states_published']}, "
                  f"frames drawn {r['frames_drawn']}; load average {r['load_average_1min']}")
    copy = copy_cost(args.copies)
    print(f"the feeder's copy of one state: median {copy['median_us']} us, 99th percentile "
          f"{copy['p99_us']} us ({copy['ink_cells']} ink cells)")
    if args.json:
        path = Path(args.json)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps({"seconds": args.seconds, "runs": runs, "copy": copy},
                                   indent=2) + "\n")


if __name__ == "__main__":
    main()
