"""Status figures and health, from frame stats and what the parts report."""

from __future__ import annotations

import pytest

from onboard.core.service_stats import FrameStat, StatsWindow, service_health

MS = 1_000_000


def test_window_figures_cover_only_the_window() -> None:
    window = StatsWindow(window_ns=1000 * MS)
    for index in range(20):
        expert = "bev" if index % 4 else "baseline"
        window.add(FrameStat(index * 100 * MS, expert, (50 + index) * MS, 40 * MS, index))
    summary = window.summary(now_ns=1900 * MS, started_ns=0)
    # Frames finished in the last second: t = 0.9 .. 1.9 s, 11 of them.
    assert summary["fps"] == pytest.approx(11.0)
    assert summary["expert_share"]["bev"] + summary["expert_share"]["baseline"] == pytest.approx(1)
    assert summary["latency_ms"]["p50"] == pytest.approx(50 + 14)
    assert summary["inference_ms"]["p99"] == pytest.approx(40)
    # Totals count every frame since start.
    assert summary["frames_by_expert"] == {"bev": 15, "baseline": 5}
    assert summary["detections"] == sum(range(20))


def test_a_young_service_divides_by_its_age_not_the_window() -> None:
    window = StatsWindow(window_ns=5000 * MS)
    window.add(FrameStat(400 * MS, "bev", 1, 1, 0))
    window.add(FrameStat(500 * MS, "bev", 1, 1, 0))
    assert window.summary(now_ns=1000 * MS, started_ns=0)["fps"] == pytest.approx(2.0)
    empty = StatsWindow(5000 * MS).summary(now_ns=10, started_ns=0)
    assert empty["latency_ms"] == {"p50": None, "p99": None}


def test_health_names_each_problem() -> None:
    assert service_health("ok", True, False, "rangefinder", [("x", 0)], 0) == ("ok", [])
    verdict, problems = service_health("lost", True, False, None, [("messages", 3)], 2)
    assert verdict == "degraded"
    assert problems == [
        "autopilot link lost",
        "no fresh altitude: every frame goes to the baseline expert",
        "3 messages dropped",
        "2 frames failed",
    ]
    assert service_health("ok", False, False, "terrain", [], 0) == (
        "down",
        ["camera not delivering"],
    )
    assert service_health("ok", False, True, "terrain", [], 0)[0] == "degraded"


def test_a_recorder_that_cannot_write_degrades_the_health() -> None:
    from onboard.core.service_stats import recorder_problem, service_health

    full = {"disk_full": True, "dropped": {"write errors": 7639}, "last_error": "ENOSPC"}
    assert recorder_problem(full) == "recorder: disk full (7639 write errors)"
    failing = {"disk_full": False, "dropped": {"write errors": 3}, "last_error": "EIO"}
    assert recorder_problem(failing) == "recorder: 3 write errors (EIO)"
    assert recorder_problem({"disk_full": False, "dropped": {"frames": 2}}) is None
    verdict, problems = service_health("ok", True, False, "rangefinder", [], 0, full)
    assert verdict == "degraded"
    assert problems == ["recorder: disk full (7639 write errors)"]
    assert service_health("ok", True, False, "rangefinder", [], 0, None) == ("ok", [])
