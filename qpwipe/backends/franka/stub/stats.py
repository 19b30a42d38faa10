"""The robot stub's counters, :class:`StubStats`: what the loop did on time or late, what the
client sent and what was refused or ignored, how the motions ended, and the round trips."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

ROUND_TRIP_BUCKETS_US = (100, 200, 300, 500, 700, 1000)
"""Upper edges [us] of the round-trip histogram in :class:`StubStats`."""


@dataclass(slots=True)
class StubStats:
    """Counters of a running stub (written by its loop thread; read :meth:`as_dict` for a
    consistent-enough copy). Times in microseconds.

    Attributes:
        ticks: 1 ms cycles run.
        states_sent: RobotState datagrams sent.
        late_ticks: Cycles that started more than half a period late.
        missed_deadlines: Cycles that started more than a full period late (a client sees a
            state as missing).
        max_lateness_us: Worst start lateness of a cycle.
        schedule_resyncs: Times the schedule was reset after a stall of more than 50 ms.
        connections_accepted: TCP connections taken as the client.
        connections_refused: Connections reset because a client was already connected.
        sessions: Clients that completed Connect.
        client_disconnects: Clients that closed or lost their connection.
        disconnects_in_motion: Of those, the ones that left during a motion.
        version_mismatches: Connect requests with another protocol version.
        tcp_unknown_commands, tcp_bad_sizes, tcp_truncated, tcp_out_of_order,
        tcp_invalid_payloads: Malformed TCP messages (each closed its connection).
        handshake_timeouts: Connections closed for not sending Connect in time.
        invalid_arguments: Requests answered ``kInvalidArgumentRejected``.
        rejected_commands: Requests answered ``kCommandNotPossibleRejected``.
        motions_started, motions_finished, motions_aborted, motions_stopped: Motion outcomes.
        commands_in_time: Commands that answered the latest state before the next was due.
        commands_lost: Motion cycles without such a command (the last torque was reused).
        commands_lost_excused: Lost commands not counted towards the limit because the state
            to answer went out less than half a period before the tick was due (the stub was
            catching up after a stall of its own).
        max_lost_in_a_row: Longest run of lost commands.
        udp_wrong_size, udp_foreign, udp_stale, udp_future, udp_duplicate, udp_invalid,
        udp_outside_motion: Ignored datagrams.
        communication_violations, torque_range_violations, torque_rate_violations: Reflexes.
        error_recoveries: AutomaticErrorRecovery requests that cleared a reflex.
        internal_errors: Exceptions caught in the loop (the client is dropped).
        last_success_rate: ``control_command_success_rate`` of the last motion state.
        peak_contact_force_n: The largest true force [N] with which the plant's pad pressed on
            its board (a simulated plant that models the contact; 0 otherwise): what a test
            of a broken force reading measures, which the robot's own estimate may hide.
        round_trips, round_trip_sum_us, round_trip_max_us: Time from sending a state to
            receiving the command that answers it (accepted commands only).
        round_trip_histogram: Counts of those round trips below each edge of
            :data:`ROUND_TRIP_BUCKETS_US`, the last bucket holding the rest.
    """

    ticks: int = 0
    states_sent: int = 0
    late_ticks: int = 0
    missed_deadlines: int = 0
    max_lateness_us: float = 0.0
    schedule_resyncs: int = 0
    connections_accepted: int = 0
    connections_refused: int = 0
    sessions: int = 0
    client_disconnects: int = 0
    disconnects_in_motion: int = 0
    version_mismatches: int = 0
    tcp_unknown_commands: int = 0
    tcp_bad_sizes: int = 0
    tcp_truncated: int = 0
    tcp_out_of_order: int = 0
    tcp_invalid_payloads: int = 0
    handshake_timeouts: int = 0
    invalid_arguments: int = 0
    rejected_commands: int = 0
    motions_started: int = 0
    motions_finished: int = 0
    motions_aborted: int = 0
    motions_stopped: int = 0
    commands_in_time: int = 0
    commands_lost: int = 0
    commands_lost_excused: int = 0
    max_lost_in_a_row: int = 0
    udp_wrong_size: int = 0
    udp_foreign: int = 0
    udp_stale: int = 0
    udp_future: int = 0
    udp_duplicate: int = 0
    udp_invalid: int = 0
    udp_outside_motion: int = 0
    communication_violations: int = 0
    torque_range_violations: int = 0
    torque_rate_violations: int = 0
    error_recoveries: int = 0
    internal_errors: int = 0
    peak_contact_force_n: float = 0.0
    last_success_rate: float = 0.0
    round_trips: int = 0
    round_trip_sum_us: float = 0.0
    round_trip_max_us: float = 0.0
    round_trip_histogram: list[int] = field(
        default_factory=lambda: [0] * (len(ROUND_TRIP_BUCKETS_US) + 1)
    )

    @property
    def round_trip_mean_us(self) -> float:
        """Mean time from sending a state to receiving the command answering it [us]."""
        return self.round_trip_sum_us / self.round_trips if self.round_trips else 0.0

    @property
    def success_rate(self) -> float:
        """Fraction of motion cycles whose command arrived in time (all motions so far)."""
        total = self.commands_in_time + self.commands_lost + self.commands_lost_excused
        return self.commands_in_time / total if total else 1.0

    def as_dict(self) -> dict[str, Any]:
        """A copy of every counter (plus ``round_trip_mean_us`` and ``success_rate``)."""
        data: dict[str, Any] = {}
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            data[f.name] = list(value) if isinstance(value, list) else value
        data["round_trip_mean_us"] = self.round_trip_mean_us
        data["success_rate"] = self.success_rate
        return data

    def snapshot(self) -> StubStats:
        """An independent copy."""
        names = {f.name for f in dataclasses.fields(self)}
        return StubStats(**{k: v for k, v in self.as_dict().items() if k in names})

    def record_round_trip(self, rtt_ns: int) -> None:
        """Count one accepted command that arrived ``rtt_ns`` [ns] after its state was sent."""
        rtt_us = rtt_ns / 1000
        self.round_trips += 1
        self.round_trip_sum_us += rtt_us
        self.round_trip_max_us = max(self.round_trip_max_us, rtt_us)
        bucket = len(ROUND_TRIP_BUCKETS_US)
        for index, edge in enumerate(ROUND_TRIP_BUCKETS_US):
            if rtt_us < edge:
                bucket = index
                break
        self.round_trip_histogram[bucket] += 1


__all__ = ["ROUND_TRIP_BUCKETS_US", "StubStats"]
