"""The ``qpwipe wipe`` job: the wiping task run once on a backend (:mod:`~qpwipe.apps.wipe.job`),
its per-cycle log (:mod:`~qpwipe.apps.wipe.log`, streamed to disk during the run by
:mod:`~qpwipe.apps.wipe.log_stream`), its figures of merit, targets and losses
(:mod:`~qpwipe.apps.wipe.metrics`) and its figures (:mod:`~qpwipe.apps.wipe.plots`, imported
only when figures are drawn).
"""

from qpwipe.apps.wipe.job import (
    WipeResult,
    make_backend,
    make_controller,
    run_wipe,
    write_outputs,
)
from qpwipe.apps.wipe.log import WipeLog
from qpwipe.apps.wipe.log_stream import LogStream, read_log_stream
from qpwipe.apps.wipe.metrics import (
    TARGETS,
    check_targets,
    command_losses,
    compute_metrics,
    format_summary,
    targets_for,
)

__all__ = [
    "TARGETS",
    "LogStream",
    "WipeLog",
    "WipeResult",
    "check_targets",
    "command_losses",
    "compute_metrics",
    "format_summary",
    "make_backend",
    "make_controller",
    "read_log_stream",
    "run_wipe",
    "targets_for",
    "write_outputs",
]
