"""Who the autopilot is: a steady heartbeat locks, silence re-locks, the rest is refused."""

from __future__ import annotations

from onboard.core.autopilot_lock import STEADY_HEARTBEATS, STEADY_STREAM, AutopilotLock

S = 1_000_000_000
REAL, SPOOF = (1, 1), (1, 1)
REAL_AT, SPOOF_AT = ("127.0.0.1", 14555), ("127.0.0.1", 40000)


def beat(lock: AutopilotLock, sender: tuple, address: tuple, start_s: float, count: int) -> list:
    return [lock.heartbeat(sender, address, int((start_s + i) * S)) for i in range(count)]


def test_one_heartbeat_sent_first_does_not_keep_the_real_autopilot_out() -> None:
    lock = AutopilotLock(0, 0, 3 * S)
    assert lock.heartbeat((7, 1), SPOOF_AT, 0) is None  # spoke first, then fell silent
    events = beat(lock, REAL, REAL_AT, 0.5, STEADY_HEARTBEATS)
    assert events[-1] == "locked onto autopilot 1/1"
    assert lock.locked == REAL
    assert lock.address == REAL_AT


def test_state_comes_only_from_the_locked_component_its_gimbals_and_its_address() -> None:
    lock = AutopilotLock(0, 0, 3 * S, extra_components=(154,))
    assert not lock.accepts(REAL, REAL_AT)  # before the lock
    beat(lock, REAL, REAL_AT, 0.0, STEADY_HEARTBEATS)
    assert lock.accepts(REAL, REAL_AT)
    assert lock.accepts((1, 154), REAL_AT)  # the gimbal
    assert not lock.accepts((1, 99), REAL_AT)  # component 99 sent 777 m and roll 1 rad
    assert not lock.accepts((2, 1), REAL_AT)
    assert not lock.accepts(REAL, SPOOF_AT)  # the same ids from another port
    assert lock.refused == {
        "before the lock": 1,
        "other component": 1,
        "other system": 1,
        "another address": 1,
    }


def test_silence_re_locks_onto_another_steady_autopilot_but_never_under_a_speaking_one() -> None:
    lock = AutopilotLock(0, 0, 3 * S)
    beat(lock, REAL, REAL_AT, 0.0, STEADY_HEARTBEATS)  # its last beat at 1 s
    # The locked one falls silent; 3.5 s later another autopilot, never heard before,
    # takes over.
    events = beat(lock, (2, 1), ("127.0.0.1", 5000), 4.5, 3)
    assert [e for e in events if e] == ["autopilot 1/1 silent for 4.5 s: locked onto 2/1"]
    assert lock.locked == (2, 1)
    assert lock.changes == 2


def test_a_source_heard_while_the_locked_autopilot_spoke_never_takes_the_lock() -> None:
    # A flood: the spoofer streams beside the real autopilot until the kernel drops the
    # real one's datagrams; its silence must not hand the lock to the spoofer.
    lock = AutopilotLock(0, 0, 3 * S, relock_after_ns=30 * S)
    beat(lock, REAL, REAL_AT, 0.0, STEADY_HEARTBEATS)
    assert beat(lock, SPOOF, SPOOF_AT, 1.5, 2) == [None, None]  # heard while REAL speaks
    assert beat(lock, SPOOF, SPOOF_AT, 5.0, 60) == [None] * 60  # REAL silent for a minute
    assert lock.locked == REAL
    assert lock.address == REAL_AT


def test_re_locking_waits_for_a_silence_far_longer_than_a_flood_can_cause() -> None:
    lock = AutopilotLock(0, 0, 3 * S, relock_after_ns=30 * S)
    beat(lock, REAL, REAL_AT, 0.0, STEADY_HEARTBEATS)  # last beat at 1 s
    other = ("127.0.0.1", 5000)
    assert [e for e in beat(lock, (2, 1), other, 10.0, 21) if e] == []  # up to 30 s: no
    events = beat(lock, (2, 1), other, 31.5, 2)
    assert events[0] == "autopilot 1/1 silent for 30.5 s: locked onto 2/1"


def test_relock_after_zero_never_re_locks() -> None:
    lock = AutopilotLock(0, 0, 3 * S, relock_after_ns=0)
    beat(lock, REAL, REAL_AT, 0.0, STEADY_HEARTBEATS)
    assert beat(lock, REAL, ("127.0.0.1", 14999), 100.0, 5) == [None] * 5
    assert lock.address == REAL_AT


def test_a_pinned_address_is_the_only_autopilot_believed_whoever_speaks_first() -> None:
    lock = AutopilotLock(0, 0, 3 * S, pinned=REAL_AT)
    assert beat(lock, SPOOF, SPOOF_AT, 0.0, 10) == [None] * 10  # steady, first, not pinned
    assert lock.locked is None
    assert beat(lock, REAL, REAL_AT, 10.0, STEADY_HEARTBEATS)[-1] == "locked onto autopilot 1/1"
    assert lock.address == REAL_AT


def test_an_autopilot_back_from_a_reboot_on_a_new_port_is_locked_again() -> None:
    lock = AutopilotLock(0, 0, 3 * S)
    beat(lock, REAL, REAL_AT, 0.0, STEADY_HEARTBEATS)
    events = beat(lock, REAL, ("127.0.0.1", 14999), 10.0, STEADY_HEARTBEATS)
    assert events[-1] == "autopilot 1/1 silent for 10.0 s: locked onto 1/1 at another address"
    assert lock.address == ("127.0.0.1", 14999)


def test_a_configured_system_and_component_are_the_only_ones_locked() -> None:
    lock = AutopilotLock(5, 1, 3 * S)
    assert beat(lock, REAL, REAL_AT, 0.0, 5) == [None] * 5
    assert beat(lock, (5, 2), REAL_AT, 0.0, 5) == [None] * 5
    assert beat(lock, (5, 1), REAL_AT, 0.0, STEADY_HEARTBEATS)[-1] == "locked onto autopilot 5/1"


def test_a_gap_longer_than_the_timeout_starts_the_count_again() -> None:
    lock = AutopilotLock(0, 0, 3 * S)
    assert lock.heartbeat(REAL, REAL_AT, 0) is None
    assert lock.heartbeat(REAL, REAL_AT, 10 * S) is None  # not steady: counted from 1 again
    assert lock.locked is None
    assert lock.heartbeat(REAL, REAL_AT, 11 * S) == "locked onto autopilot 1/1"


def test_a_heartbeat_and_its_stream_lock_within_a_fraction_of_a_second() -> None:
    lock = AutopilotLock(0, 0, 3 * S)
    assert lock.heartbeat(REAL, REAL_AT, 0) is None
    # The stream of another address does not count for this one.
    assert [lock.message(REAL, SPOOF_AT, i * S // 100) for i in range(20)] == [None] * 20
    events = [lock.message(REAL, REAL_AT, i * S // 50) for i in range(1, STEADY_STREAM + 1)]
    assert events[-1] == "locked onto autopilot 1/1"
    assert events[:-1] == [None] * (STEADY_STREAM - 1)
