"""Studies that compare qpwipe's QP controller with the seed's impedance controller.

``qpwipe study stiffness``
    the seed's section 2.2 again: the franka_ros Cartesian impedance controller at translational
    stiffness 230, 250 and 270 N/m, damping held at its nominal value (``D = 2 sqrt(200)`` per
    axis, ``impedance.damping_stiffness = 200``), and the QP controller, on the same scene, path
    and board friction.
``qpwipe study robustness``
    a grid of scenarios held to the targets, run on Dask: :mod:`qpwipe.apps.study.robustness`.
    Its ``sweep`` grid is the sweeps below.
:func:`~qpwipe.apps.study.sweeps.sweep_specs`
    where each controller breaks: board friction 0.1, 0.3, 0.5, 0.8; the simulated robot's link
    masses 10 % lighter and heavier than the controller's model (``perturbation.mass_scale``
    0.9, 1.1); the wiping speed doubled (``task.lap_duration_s`` halved). Every point runs the
    QP controller and the impedance controller at the seed's middle stiffness (250 N/m, the same
    nominal damping); ``run_study("sweep", sweep_specs(), out)`` draws its overview figures.

The stiffness study's runs are independent simulations: they go to a process pool (one
:func:`~qpwipe.apps.wipe.job.run_wipe` per worker process, ``figures=False``, nothing written by
the worker); the parent writes, for each run, ``<out>/<run>/tool_xyz.png`` (the tool's x, y, z
against time, desired and actual: the seed's Fig. 1-3), ``<out>/<run>/top_view.png`` (desired
and actual path on the board), ``metrics.json`` and ``trace.npz``; and for the study
``table.md``, ``table.json`` and three overview figures (``top_views.png``, ``path_errors.png``,
``spectra.png``); after the stiffness study, ``side_by_side.mp4``: the impedance run at the
middle stiffness against the QP run (:mod:`~qpwipe.apps.study.stiffness_video`). Every file is
written atomically. A run that raises is a row marked ``failed``
with the reason; the study goes on.

The parts: :mod:`~qpwipe.apps.study.specs` (what a run is and what it gives back),
:mod:`~qpwipe.apps.study.pool` (the run machinery: specs to outcomes in worker processes),
:mod:`~qpwipe.apps.study.worker` (one run: the wipe job, its trace and measures),
:mod:`~qpwipe.apps.study.sweeps` (the stiffness study's and the sweeps' runs),
:mod:`~qpwipe.apps.study.analysis` (the measures), :mod:`~qpwipe.apps.study.tables`,
:mod:`~qpwipe.apps.study.figures`, :mod:`~qpwipe.apps.study.folder` (the run files, read back to
re-plot), :mod:`~qpwipe.apps.study.run` (a whole study) and
:mod:`~qpwipe.apps.study.stiffness_video`.
"""

from qpwipe.apps.study.analysis import (
    OSC_CUTOFF_HZ,
    analyse_trace,
    approach_overshoot,
    error_spectrum,
    filtered_equilibrium,
    load_trace,
    path_frame,
)
from qpwipe.apps.study.figures import (
    plot_overview,
    plot_tool_xyz,
    plot_top_view,
)
from qpwipe.apps.study.folder import (
    load_outcomes,
    replot,
    write_run_files,
)
from qpwipe.apps.study.pool import (
    run_specs,
)
from qpwipe.apps.study.run import (
    StudyResult,
    run_study,
)
from qpwipe.apps.study.specs import (
    NOMINAL_FRICTION,
    SEED_DAMPING_STIFFNESS,
    RunOutcome,
    RunSpec,
)
from qpwipe.apps.study.sweeps import (
    SEED_STIFFNESSES,
    SWEEP_FRICTIONS,
    SWEEP_MASS_SCALES,
    SWEEP_SPEED_FACTORS,
    SWEEP_STIFFNESS,
    SWEEPS,
    stiffness_specs,
    sweep_specs,
)
from qpwipe.apps.study.tables import (
    format_table,
    outcome_row,
    write_tables,
)
from qpwipe.apps.study.worker import (
    run_spec,
)

__all__ = [
    "NOMINAL_FRICTION",
    "OSC_CUTOFF_HZ",
    "SEED_DAMPING_STIFFNESS",
    "SEED_STIFFNESSES",
    "SWEEPS",
    "SWEEP_FRICTIONS",
    "SWEEP_MASS_SCALES",
    "SWEEP_SPEED_FACTORS",
    "SWEEP_STIFFNESS",
    "RunOutcome",
    "RunSpec",
    "StudyResult",
    "analyse_trace",
    "approach_overshoot",
    "error_spectrum",
    "filtered_equilibrium",
    "format_table",
    "load_outcomes",
    "load_trace",
    "outcome_row",
    "path_frame",
    "plot_overview",
    "plot_tool_xyz",
    "plot_top_view",
    "replot",
    "run_spec",
    "run_specs",
    "run_study",
    "stiffness_specs",
    "sweep_specs",
    "write_run_files",
    "write_tables",
]
