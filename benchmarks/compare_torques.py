"""The torques of a whole default run, compared between two checkouts.

Usage::

    # in each checkout, with its own venv: run the default scenario, save its torques
    .venv/bin/python benchmarks/compare_torques.py save /tmp/tq/main.npz
    # then, with either venv: the largest difference of the logged torques
    .venv/bin/python benchmarks/compare_torques.py compare /tmp/tq/main.npz /tmp/tq/branch.npz

``save`` runs :func:`qpwipe.apps.wipe.job.run_wipe` on the default :class:`Scenario` (MuJoCo,
not paced, no files) and writes the log's total torque ``tau`` [N m] and the torque without
gravity ``tau_cmd`` [N m] of every cycle. ``compare`` prints the cycles of each, the largest
absolute difference [N m] and the cycle where it is, and writes nothing. Never asserts.
"""

from __future__ import annotations

import argparse
import json

import numpy as np


def save(path: str) -> None:
    from qpwipe.apps.scenario import Scenario
    from qpwipe.apps.wipe.job import run_wipe

    result = run_wipe(Scenario(), figures=False)
    log = result.log
    n = log.n
    np.savez(path, tau=np.asarray(log.tau[:n]), tau_cmd=np.asarray(log.tau_cmd[:n]),
             t=np.asarray(log.t[:n]))
    print(json.dumps({"saved": path, "cycles": int(n)}))


def compare(a: str, b: str) -> None:
    first, second = np.load(a), np.load(b)
    out: dict[str, object] = {"cycles": [len(first["t"]), len(second["t"])]}
    n = min(len(first["t"]), len(second["t"]))
    for name in ("tau", "tau_cmd"):
        diff = np.abs(first[name][:n] - second[name][:n])
        worst = int(np.argmax(diff.max(axis=1))) if n else 0
        out[f"{name}_max_abs_diff_n_m"] = float(diff.max()) if n else 0.0
        out[f"{name}_worst_cycle"] = worst
    print(json.dumps(out))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    sub.add_parser("save").add_argument("path")
    c = sub.add_parser("compare")
    c.add_argument("a")
    c.add_argument("b")
    args = parser.parse_args()
    if args.command == "save":
        save(args.path)
    else:
        compare(args.a, args.b)


if __name__ == "__main__":
    main()
