"""The per-cycle log streamed to disk while the run goes on, so a crash keeps what ran.

:class:`LogStream` appends a :class:`~qpwipe.apps.wipe.log.WipeLog`'s rows to one file,
``log.stream`` in the output folder, in chunks of ``chunk_rows`` cycles, from a writer thread.
The 1 kHz path does nothing for it: the log's arrays are preallocated for the whole run and a
row is never written again once the log's count ``n`` has passed it, so the thread reads
``n`` every ``poll_s`` and writes the complete rows from its own position, straight from
the arrays (no copy, no queue, no lock on the hot path). Each chunk is one ``os.writev``
call and one ``fsync``, during which the thread does not hold the GIL; what it does hold it for
is slicing the chunk's buffers out of byte views made once: 3 µs of CPU a chunk of 1000
rows (``python benchmarks/log_stream_chunk.py``).

The file: the magic line ``QPWIPE-LOG-STREAM 1``, a ``uint32`` length and a JSON header (each
field's name, numpy dtype and row shape, the chunk size, the names of the phase and status
codes), then chunks, each ``b"CHNK"``, ``uint32`` first row, ``uint32`` row count, then every
field's rows in the header's order. A chunk cut short by a crash or a full disk is dropped by
:func:`read_log_stream`, which returns every complete one.

A write that fails (a full disk, a removed folder) stops the stream: :attr:`LogStream.error`
holds it and ``on_error`` is called once, from the writer thread (the job stops the loop
then: the robot gets the hold, see :func:`qpwipe.apps.wipe.job.run_wipe`).
"""

from __future__ import annotations

import json
import os
import struct
import threading
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from qpwipe.apps.wipe.log import WipeLog
from qpwipe.errors import OutputError

MAGIC = b"QPWIPE-LOG-STREAM 1\n"
CHUNK_MAGIC = b"CHNK"
_LENGTH = struct.Struct("<I")
_CHUNK = struct.Struct("<4sII")
STREAM_NAME = "log.stream"
"""The stream's file name in the output folder."""


class LogStream:
    """Writes ``log``'s rows to ``path`` in chunks from a writer thread (module docstring).

    Args:
        path: The stream file (created, or truncated).
        log: The log whose rows are written (its arrays are read, never changed).
        chunk_rows: Rows a chunk (1000: one second of a 1 kHz run).
        poll_s: How often [s] the thread looks at the log's count.
        extra_header: More JSON-able entries for the header (the names of codes).

    Attributes:
        rows_written: Rows of the complete chunks on disk.
        chunks_written: Their number.
        error: The write failure that stopped the stream, or None.
        on_error: Called once with the failure, from the writer thread.
    """

    def __init__(self, path: Path, log: WipeLog, chunk_rows: int = 1000, poll_s: float = 0.05,
                 extra_header: dict[str, Any] | None = None) -> None:
        if isinstance(chunk_rows, bool) or not isinstance(chunk_rows, int) or chunk_rows < 1:
            raise OutputError(f"LogStream: chunk_rows must be an integer >= 1, got {chunk_rows!r}")
        self.path = Path(path)
        self.log = log
        self.chunk_rows = chunk_rows
        self.poll_s = float(poll_s)
        self.rows_written = 0
        self.chunks_written = 0
        self.error: OSError | None = None
        self.on_error: Callable[[OSError], None] | None = None
        names = log.field_names
        self._arrays = [getattr(log, name) for name in names]
        # byte views of the whole arrays, made once: a chunk only slices them
        self._views = [memoryview(array).cast("B") for array in self._arrays]
        self._row_bytes = [array.nbytes // max(len(array), 1) for array in self._arrays]
        header = {
            "fields": [[name, array.dtype.str, list(array.shape[1:])]
                       for name, array in zip(names, self._arrays, strict=True)],
            "chunk_rows": chunk_rows,
            **(extra_header or {}),
        }
        encoded = json.dumps(header).encode()
        try:
            self._fd = os.open(self.path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o666)
        except OSError as exc:
            raise OutputError(f"cannot create the log stream {str(self.path)!r}: {exc}") from exc
        try:
            self._write_all([MAGIC, _LENGTH.pack(len(encoded)), encoded])
            os.fsync(self._fd)
        except OSError as exc:
            os.close(self._fd)
            raise OutputError(f"cannot write the log stream {str(self.path)!r}: {exc}") from exc
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def start(self) -> LogStream:
        """Start the writer thread; returns ``self``."""
        self._thread = threading.Thread(target=self._run, name="qpwipe-log-stream", daemon=True)
        self._thread.start()
        return self

    def close(self, timeout_s: float = 30.0) -> None:
        """Write the remaining rows (a last, shorter chunk), stop the thread, close the file."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout_s)
            self._thread = None
        else:
            self._drain(final=True)
        if self._fd >= 0:
            os.close(self._fd)
            self._fd = -1

    def write_chunk(self, start: int, stop: int) -> None:
        """Append rows ``start`` to ``stop`` (excluded) as one chunk, and sync it to disk."""
        buffers: list[Any] = [_CHUNK.pack(CHUNK_MAGIC, start, stop - start)]
        for view, row in zip(self._views, self._row_bytes, strict=True):
            buffers.append(view[start * row:stop * row])
        self._write_all(buffers)
        os.fsync(self._fd)

    # ---------------------------------------------------------------- the thread

    def _run(self) -> None:
        while not self._stop.wait(self.poll_s):
            if not self._drain(final=False):
                return
        self._drain(final=True)

    def _drain(self, final: bool) -> bool:
        """Write the complete chunks (``final``: the rest too); False once a write failed."""
        if self.error is not None:
            return False
        n = min(self.log.n, self.log.capacity)
        while n - self.rows_written >= self.chunk_rows or (final and n > self.rows_written):
            start = self.rows_written
            stop = min(start + self.chunk_rows, n)
            try:
                self.write_chunk(start, stop)
            except OSError as exc:
                self.error = exc
                if self.on_error is not None:
                    self.on_error(exc)
                return False
            self.rows_written = stop
            self.chunks_written += 1
        return True

    def _write_all(self, buffers: list[Any]) -> None:
        views = [b if isinstance(b, memoryview) else memoryview(b) for b in buffers]
        while views:
            written = os.writev(self._fd, views)
            while views and written >= len(views[0]):
                written -= len(views[0])
                views.pop(0)
            if views and written:
                views[0] = views[0][written:]


def read_log_stream(path: str | Path) -> dict[str, Any]:
    """Every complete chunk of a stream file, joined: each field's rows by name, plus
    ``"header"`` (the JSON header) and ``"chunks"`` (the number read). A chunk cut short at
    the end is left out.

    Raises:
        OutputError: the file is not a log stream.
    """
    data = Path(path).read_bytes()
    if not data.startswith(MAGIC):
        raise OutputError(f"{path} is not a qpwipe log stream")
    offset = len(MAGIC)
    (length,) = _LENGTH.unpack_from(data, offset)
    offset += _LENGTH.size
    header = json.loads(data[offset:offset + length])
    offset += length
    fields = [(name, np.dtype(dtype), tuple(shape)) for name, dtype, shape in header["fields"]]
    row_bytes = [dtype.itemsize * int(np.prod(shape, dtype=int)) for _, dtype, shape in fields]
    parts: dict[str, list[NDArray[Any]]] = {name: [] for name, _, _ in fields}
    chunks = 0
    expected_start = 0
    while offset + _CHUNK.size <= len(data):
        magic, start, rows = _CHUNK.unpack_from(data, offset)
        size = rows * sum(row_bytes)
        if magic != CHUNK_MAGIC or start != expected_start:
            raise OutputError(f"{path}: chunk {chunks} is corrupt (at byte {offset})")
        if offset + _CHUNK.size + size > len(data):
            break  # cut short
        position = offset + _CHUNK.size
        for (name, dtype, shape), nbytes in zip(fields, row_bytes, strict=True):
            block = np.frombuffer(data, dtype=dtype, count=rows * nbytes // dtype.itemsize,
                                  offset=position)
            parts[name].append(block.reshape((rows, *shape)))
            position += rows * nbytes
        offset = position
        expected_start += rows
        chunks += 1
    result: dict[str, Any] = {
        name: (np.concatenate(blocks) if blocks else np.zeros((0, *shape), dtype=dtype))
        for (name, dtype, shape), blocks in zip(fields, parts.values(), strict=True)
    }
    result["header"] = header
    result["chunks"] = chunks
    return result


__all__ = ["CHUNK_MAGIC", "MAGIC", "STREAM_NAME", "LogStream", "read_log_stream"]
