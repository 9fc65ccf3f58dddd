"""Clock sync: min-RTT filtering, drift, the message-time fallback, reboots."""

from __future__ import annotations

import random
from typing import Tuple

from hypothesis import given
from hypothesis import strategies as st

from onboard.core.clock import ClockSync

S = 1_000_000_000
MS = 1_000_000


def remote_of(local_ns: int, offset_ns: int, drift_ppm: float, start_ns: int) -> int:
    """A remote clock that reads local - offset and gains drift_ppm against it."""
    return int((local_ns - start_ns) * (1 + drift_ppm * 1e-6) + (start_ns - offset_ns))


def exchange(
    clock: ClockSync,
    t_ns: int,
    offset_ns: int,
    drift_ppm: float,
    start_ns: int,
    up_ns: int,
    down_ns: int,
) -> None:
    remote = remote_of(t_ns + up_ns, offset_ns, drift_ppm, start_ns)
    clock.add_timesync(t_ns, remote, t_ns + up_ns + down_ns)


def simulate(offset_ns: int, drift_ppm: float, seed: int) -> Tuple[int, int, float]:
    """A minute of TIMESYNC at 10 Hz, 5 % lost, replies 0–50 ms late, read 1 s later.

    Returns (error ns, best round trip ns, estimated drift).
    """
    rng = random.Random(seed)
    clock = ClockSync()
    start = 5 * S
    t = start
    for _ in range(600):
        t += S // 10
        if rng.random() < 0.05:
            continue
        exchange(
            clock, t, offset_ns, drift_ppm, start, rng.randint(0, 2 * MS), rng.randint(0, 50 * MS)
        )
    estimate = clock.estimate(t)
    assert estimate is not None
    assert estimate.source == "timesync"
    probe_local = t + S
    true_remote = remote_of(probe_local, offset_ns, drift_ppm, start)
    error = abs(estimate.to_local_ns(true_remote) - probe_local)
    return error, estimate.best_rtt_ns, estimate.drift


@given(
    # The autopilot booted before the window starts: its time stays positive.
    st.integers(-(10**12), 4 * S),
    st.floats(-50.0, 50.0),
    st.integers(0, 2**32),
)
def test_the_error_is_bounded_by_half_the_best_round_trip(
    offset_ns: int, drift_ppm: float, seed: int
) -> None:
    # The guarantee of a min-RTT filter: whatever the jitter did, the offset is
    # off by at most half the best round trip, plus the drift's error carried
    # from the best exchange (at most 21 s back) to the instant read.
    error, best_rtt, drift = simulate(offset_ns, drift_ppm, seed)
    # local - remote loses drift_ppm µs a second when the remote clock gains it.
    drift_error = abs(drift - (-drift_ppm * 1e-6 / (1 + drift_ppm * 1e-6)))
    assert error <= best_rtt / 2 + drift_error * 21e9 + 20_000


def test_with_50_ms_jitter_the_error_is_typically_under_a_millisecond() -> None:
    runs = [simulate(-123 * S, 20.0, seed) for seed in range(40)]
    errors = sorted(error for error, _, _ in runs)
    assert errors[len(errors) // 2] < 0.5 * MS
    assert errors[int(0.9 * len(errors))] < 1 * MS
    drift_errors_ppm = sorted(abs(drift * 1e6 + 20.0) for _, _, drift in runs)
    assert drift_errors_ppm[int(0.9 * len(runs))] < 10.0


def test_drift_is_tracked() -> None:
    clock = ClockSync()
    start = 0
    for i in range(1, 200):
        exchange(clock, start + i * S // 2, 3 * S, 20.0, start, 100_000, 100_000)
    estimate = clock.estimate()
    assert estimate is not None
    # The remote clock gains 20 ppm, so local - remote falls by 20 µs a second.
    assert abs(estimate.drift * 1e6 - (-20.0)) < 0.5


def test_message_times_are_the_fallback_and_keep_to_the_fastest_message() -> None:
    clock = ClockSync()
    rng = random.Random(1)
    offset = 77 * S
    t = 100 * S
    for _ in range(300):
        t += 50 * MS
        latency = 3 * MS + rng.randint(0, 40 * MS)
        clock.add_message_time(t - offset, t + latency)
    estimate = clock.estimate(t)
    assert estimate is not None
    assert estimate.source == "message_times"
    # Latency only adds: the estimate is the smallest latency seen (≥ 3 ms).
    assert 3 * MS <= estimate.offset_at(t) - offset < 5 * MS


def test_a_faster_message_lowers_the_offset_at_once_as_a_refit_would() -> None:
    """Between the 5 Hz refits, a message below the envelope sets the offset on the
    fitted drift: its own offset, the estimate a fresh fit of the same samples gives."""
    rng = random.Random(2)
    offset = 77 * S
    t = 100 * S
    clock = ClockSync()
    lowered = 0
    for i in range(1500):  # 45 s: a drift (20 ppm) is fitted too
        t += 30 * MS
        # A lucky fast packet now and then, among slow ones.
        latency = 1 * MS if i % 97 == 0 else 5 * MS + rng.randint(0, 40 * MS)
        remote, arrival = t - offset + (t - 100 * S) // 50_000, t + latency
        before = clock.estimate(arrival)
        clock.add_message_time(remote, arrival)
        cached = clock.estimate(arrival)  # asked after every message, as telemetry does
        assert cached is not None
        if before is None or arrival - remote >= before.offset_at(arrival):
            continue
        lowered += 1
        assert cached.offset_at(arrival) == arrival - remote
        refitted = ClockSync()
        for sample in list(clock._arrivals):
            refitted.add_message_time(sample.local_ns - sample.offset_ns, sample.local_ns)
        expected = refitted.estimate(arrival)
        assert expected is not None
        assert cached.offset_at(arrival) == expected.offset_at(arrival)
    assert lowered >= 5


def test_timesync_is_preferred_while_fresh() -> None:
    clock = ClockSync(timesync_stale_ns=5 * S)
    clock.add_message_time(1 * S, 101 * S + 20 * MS)
    clock.add_timesync(101 * S, 1 * S, 101 * S + 2 * MS)
    fresh = clock.estimate(102 * S)
    assert fresh is not None
    assert fresh.source == "timesync"
    stale = clock.estimate(110 * S)
    assert stale is not None
    assert stale.source == "message_times"


def test_a_reboot_resets_the_estimate() -> None:
    clock = ClockSync()
    for i in range(1, 20):
        clock.add_timesync(i * S, 500 * S + i * S, i * S + MS)
    assert clock.reboots == 0
    # The autopilot restarts: its time starts again near zero, and the third message in a
    # row with a time that stepped back confirms it.
    for k in range(3):
        clock.add_timesync((21 + k) * S, (1 + k) * S, (21 + k) * S + MS)
    assert clock.reboots == 1
    assert clock.time_travel == 2  # the two before the confirmation, not used
    estimate = clock.estimate()
    assert estimate is not None
    assert estimate.samples == 1
    assert estimate.offset_ns == 23 * S + MS // 2 - 3 * S


def test_a_forged_old_time_between_genuine_ones_is_no_reboot() -> None:
    clock = ClockSync()
    for i in range(1, 20):
        clock.add_message_time(500 * S + i * S, i * S + MS)
        if i % 3 == 0:  # a frame stamped an hour ago, between the genuine ones
            clock.add_message_time(1 * S, i * S + 2 * MS)
    assert clock.reboots == 0
    assert clock.time_travel == 6
    estimate = clock.estimate()
    assert estimate is not None
    assert estimate.samples == 19


def test_jitter_reordering_is_no_reboot() -> None:
    clock = ClockSync()
    clock.add_message_time(10 * S, 20 * S)
    clock.add_message_time(10 * S - 40 * MS, 20 * S + MS)
    assert clock.reboots == 0


def test_impossible_exchanges_are_ignored() -> None:
    clock = ClockSync()
    assert not clock.add_timesync(10 * S, 5 * S, 9 * S)  # answered before asked
    assert not clock.add_timesync(10 * S, 0, 11 * S)
    assert clock.estimate() is None


def test_bursts_of_forged_times_make_one_reboot_in_ten_seconds() -> None:
    clock = ClockSync()
    t = 1
    for _burst in range(5):  # three old times each second, the genuine ones between
        for _ in range(10):
            clock.add_message_time(500 * S + t * 100 * MS, t * 100 * MS)
            t += 1
        for _ in range(3):
            clock.add_message_time(1 * S, t * 100 * MS)
    assert clock.reboots == 1
    assert clock.time_travel == 5 * 3 - 1
