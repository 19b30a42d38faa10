"""What was lost between the controller and the robot is reported: a client made late on
purpose against ``qpwipe stub``; its skipped states, late commands and success rates in
``metrics.json`` and the summary, checked against the stub's own counters. Row of issue 17:
"a stub run where 525 states (2-5 %) were skipped and 12 % of commands came late:
metrics.json reports 4 misses and has no field for skipped states or the command success
rate"."""

from __future__ import annotations

import time

import pytest

from qpwipe.apps.scenario import scenario_from_dict
from qpwipe.apps.stub_process import StubProcess
from qpwipe.apps.wipe.job import run_wipe
from qpwipe.apps.wipe.metrics import SUCCESS_RATE_TOLERANCE, format_summary
from qpwipe.backends.franka.stub import StubConfig
from qpwipe.robot.state import TorqueCommand

pytest.importorskip("pylibfranka")

from qpwipe.backends.franka.backend import FrankaBackend

EVERY = 20
"""Every 20th command is held back."""
DELAY_S = 2.5e-3
"""By at least 2.5 ms: that command is late and the state after its state is skipped."""


class LateFranka(FrankaBackend):
    """A Franka backend whose every :data:`EVERY`-th command leaves :data:`DELAY_S` late."""

    writes = 0

    def write(self, command: TorqueCommand) -> None:
        self.writes += 1
        if self.writes % EVERY == 0:
            time.sleep(DELAY_S)
        super().write(command)


@pytest.mark.slow
def test_skipped_states_late_commands_and_success_rates_are_reported() -> None:
    scenario = scenario_from_dict({"run": {"max_duration_s": 2.5, "backend": "franka"}})
    with StubProcess(StubConfig(plant="pinocchio", lost_command_limit=200)) as stub:
        backend = LateFranka(stub.host)
        try:
            before = stub.stats()
            result = run_wipe(scenario, backend=backend, figures=False)
        finally:
            backend.close()
        stats = stub.stats()
    m = result.metrics
    cycles = m["cycles"]
    held_back = cycles // EVERY
    in_time = stats["commands_in_time"] - before["commands_in_time"]
    lost = (stats["commands_lost"] - before["commands_lost"]
            + stats["commands_lost_excused"] - before["commands_lost_excused"])
    print({k: m[k] for k in ("skipped_states", "late_commands", "command_success_rate",
                             "control_command_success_rate", "longest_miss_run")},
          {"in_time": in_time, "lost": lost, "cycles": cycles})
    # Each held-back command is late (it left 2.5 ms after its state arrived) and the state
    # after it is never answered (the next read returns a newer one). These are lower bounds:
    # on a loaded host the stub and this process lose more.
    assert m["late_commands"] >= held_back
    assert m["skipped_states"] >= held_back
    assert m["skipped_states"] == backend.missed_states
    rate = m["command_success_rate"]
    assert 0.0 <= rate <= 1.0 - 2 * held_back / (cycles + m["skipped_states"]) + 1e-9
    # the robot's own figure, as the stub reported it in every state, against the stub's
    # counters (its rate is the share of the last 100 commands in time, excused or not)
    robot = m["control_command_success_rate"]
    assert robot["samples"] >= cycles - 5
    assert robot["min"] <= robot["mean"] < SUCCESS_RATE_TOLERANCE
    assert robot["mean"] == pytest.approx(in_time / (in_time + lost), abs=0.08)
    summary = format_summary(m)
    assert "skipped_states" in summary and "late_commands" in summary
    assert "WARNING: the robot's control_command_success_rate: mean" in summary
    assert any("commands late" in w for w in m["loss_warnings"])
    assert any("success rate (this side)" in w for w in m["loss_warnings"])
