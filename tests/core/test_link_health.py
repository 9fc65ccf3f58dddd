"""Link health: losses from sequence gaps (reordering is no loss), lost and recovered links."""

from __future__ import annotations

import random

from onboard.core.link_health import LinkStats

MS = 1_000_000


def test_gaps_count_as_lost_and_reordering_does_not() -> None:
    stats = LinkStats(timeout_ns=1000 * MS)
    rng = random.Random(4)
    kept = [i for i in range(2000) if rng.random() > 0.05]
    # Only gaps between the first and last frame heard can be seen.
    expected_lost = max(kept) - min(kept) + 1 - len(kept)
    # Shuffle locally, as 0–50 ms of jitter does.
    for i in range(0, len(kept) - 3, 3):
        kept[i], kept[i + 2] = kept[i + 2], kept[i]
    for i, seq in enumerate(kept):
        stats.note_message(i * MS, (1, 1), seq % 256, "ATTITUDE")
    health = stats.snapshot(len(kept) * MS)
    assert health.lost_packets == expected_lost
    assert 0.03 < health.loss_fraction < 0.07


def test_senders_are_counted_apart() -> None:
    stats = LinkStats(timeout_ns=1000 * MS)
    for i in range(10):
        stats.note_message(i * MS, (1, 1), i, "ATTITUDE")
        stats.note_message(i * MS, (1, 154), 200 + i, "GIMBAL_DEVICE_ATTITUDE_STATUS")
    assert stats.snapshot(10 * MS).lost_packets == 0


def test_a_silent_link_is_lost_once_and_recovers() -> None:
    stats = LinkStats(timeout_ns=1000 * MS)
    assert stats.snapshot(0).state == "waiting"
    stats.note_message(0, (1, 1), 0, "HEARTBEAT")
    assert not stats.check(500 * MS)
    assert stats.check(1500 * MS)
    assert not stats.check(1600 * MS)  # reported once
    assert stats.snapshot(1600 * MS).state == "lost"
    assert stats.note_message(2000 * MS, (1, 1), 1, "HEARTBEAT")  # True: recovered
    health = stats.snapshot(2000 * MS)
    assert health.state == "ok"
    assert health.link_losses == 1


def test_rates_are_per_message_type() -> None:
    stats = LinkStats(timeout_ns=1000 * MS)
    for i in range(100):
        stats.note_message(i * 50 * MS, (1, 1), i % 256, "ATTITUDE")
    rates = dict(stats.snapshot(100 * 50 * MS).rates_hz)
    assert abs(rates["ATTITUDE"] - 20.0) < 0.5


def test_a_reboot_restarting_the_sequence_is_no_loss() -> None:
    stats = LinkStats(timeout_ns=1000 * MS)
    for i in range(50):
        stats.note_message(i * MS, (1, 1), 100 + i, "ATTITUDE")
    stats.reset_sequences()
    for i in range(50):
        stats.note_message((60 + i) * MS, (1, 1), i, "ATTITUDE")
    assert stats.snapshot(120 * MS).lost_packets == 0
