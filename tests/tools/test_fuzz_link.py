"""The hostile-MAVLink campaign through the real link, small enough for CI: nothing it sends
leaves the envelope, and each kind of attack is counted under its reason."""

from __future__ import annotations

from typing import List

from tools import fuzz_link


def test_hostile_frames_are_refused_or_rejected_and_none_reaches_the_state() -> None:
    figures = fuzz_link.campaign(frames=2000, seed=3)
    assert figures["escaped"] == []
    link = figures["link"]
    assert link["state"] == "ok"
    assert link["system_id"] == 1
    assert link["bad_frames"] > 0  # the flipped bytes and random datagrams
    assert link["refused"]["another address"] > 0  # the spoofer on another port
    rejected = figures["rejected"]
    for reason in (
        "attitude: not finite",
        "position: outside WGS-84",
        "altitude_relative: height outside the envelope",
        "altitude_amsl: AMSL outside the envelope",
    ):
        assert rejected.get(reason, 0) > 0, reason
    assert figures["worst"]["altitude_relative_m"] <= 2000.0


def test_the_report_and_the_exit_status() -> None:
    lines: List[str] = []
    assert fuzz_link.main(["--frames", "300", "--seed", "4"], lines.append) == 0
    assert lines[0].startswith("fuzz_link: 300 attack frames")
    assert "values out of the envelope: 0" in lines[0]
