"""Progress bars with an ETA for long work (a study's runs, a video's frames), on stderr.

A bar shows only when its stream (stderr) is a terminal, unless forced: by the caller, or by
the environment variable ``QPWIPE_PROGRESS`` (``1``: always, ``0``: never). A log file or a
CI job gets no carriage-return noise. tqdm draws it (count, rate, elapsed and remaining
time). Only the apps and the command line use this; the library prints nothing.
"""

from __future__ import annotations

import os
import sys
from typing import Any, TextIO

ENV_VAR = "QPWIPE_PROGRESS"
"""``1``: draw the bars even off a terminal; ``0``: never draw them."""


def progress_enabled(force: bool | None = None, stream: TextIO | None = None) -> bool:
    """Whether to draw a bar: ``force`` when given, else :data:`ENV_VAR` when set to 0 or 1,
    else whether ``stream`` (default stderr) is a terminal."""
    if force is not None:
        return bool(force)
    env = os.environ.get(ENV_VAR, "").strip()
    if env in ("0", "1"):
        return env == "1"
    target = sys.stderr if stream is None else stream
    isatty = getattr(target, "isatty", None)
    return bool(isatty()) if callable(isatty) else False


def progress_bar(total: int, enabled: bool, desc: str, unit: str = "frame",
                 stream: TextIO | None = None, every_update: bool = False) -> Any:
    """A tqdm bar over ``total`` items on ``stream`` (default stderr), with rate and ETA;
    a bar that draws nothing when not ``enabled`` (same methods: ``update``, ``close``,
    ``set_postfix_str``). ``every_update``: redraw on each update (a bar over few, long items)
    rather than at most ten times a second."""
    from tqdm import tqdm

    return tqdm(total=total, unit=unit, desc=desc, disable=not enabled, leave=False,
                file=sys.stderr if stream is None else stream, dynamic_ncols=True,
                mininterval=0.0 if every_update else 0.1,
                bar_format="{desc}: {percentage:3.0f}%|{bar}| {n_fmt}/{total_fmt} {unit} "
                           "[{elapsed}<{remaining}, {rate_fmt}]{postfix}")
