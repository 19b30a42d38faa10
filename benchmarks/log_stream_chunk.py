"""What one chunk of ``log.stream`` costs (:class:`qpwipe.apps.wipe.log_stream.LogStream`).

The writer thread holds the GIL only while it slices a chunk's buffers out of the byte views
it made once; ``os.writev`` and ``os.fsync`` release it. A 1 kHz loop in the main thread can be
kept waiting for the GIL for at most that first part, measured here in CPU time (the wall
time of a loaded host says more about the host than about the code), and the whole write in
wall time for reference.

Usage::

    python benchmarks/log_stream_chunk.py [--chunks 200] [--rows 1000] [--json PATH]

Prints the figures [µs] and writes them as JSON. It never asserts a timing.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

from qpwipe.apps.files import write_json
from qpwipe.apps.machine import machine_info
from qpwipe.apps.wipe.log import WipeLog
from qpwipe.apps.wipe.log_stream import LogStream
from qpwipe.behaviours.wiping import WipingBehaviour
from qpwipe.control.controller import Controller


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--chunks", type=int, default=200)
    parser.add_argument("--rows", type=int, default=1000)
    parser.add_argument("--json", type=Path, default=None)
    args = parser.parse_args()
    log = WipeLog(args.chunks * args.rows, WipingBehaviour(Controller()))
    log.n = log.capacity  # every row complete (zeros: the values do not change the cost)
    with tempfile.TemporaryDirectory() as folder:
        stream = LogStream(Path(folder) / "log.stream", log, chunk_rows=args.rows)
        views = list(zip(stream._views, stream._row_bytes, strict=True))
        slicing_cpu = []
        writes_wall = []
        for k in range(args.chunks):
            start, stop = k * args.rows, (k + 1) * args.rows
            t0 = time.process_time()
            for _ in range(100):  # the slicing alone, 100 times (below the clock's resolution)
                buffers = [view[start * row:stop * row] for view, row in views]
            slicing_cpu.append((time.process_time() - t0) / 100 * 1e6)
            t1 = time.perf_counter()
            stream.write_chunk(start, stop)
            writes_wall.append((time.perf_counter() - t1) * 1e6)
        stream.close()
        chunk_bytes = sum(b.nbytes for b in buffers)
    figures = {
        "rows_per_chunk": args.rows,
        "chunk_bytes": chunk_bytes,
        "slicing_cpu_us": {"median": float(np.median(slicing_cpu)),
                           "p99": float(np.percentile(slicing_cpu, 99))},
        "write_chunk_wall_us": {"median": float(np.median(writes_wall)),
                                "p99": float(np.percentile(writes_wall, 99)),
                                "max": float(np.max(writes_wall))},
        "machine": machine_info(),
    }
    print(f"chunk of {args.rows} rows, {chunk_bytes} bytes")
    print(f"  buffers sliced (GIL held), CPU time: median {figures['slicing_cpu_us']['median']:.1f}"
          f" us, p99 {figures['slicing_cpu_us']['p99']:.1f} us")
    print(f"  write_chunk (writev + fsync, GIL released), wall: median "
          f"{figures['write_chunk_wall_us']['median']:.0f} us, max "
          f"{figures['write_chunk_wall_us']['max']:.0f} us")
    if args.json is not None:
        write_json(args.json, figures)


if __name__ == "__main__":
    main()
