"""The hostile-MAVLink campaign through the real link, small enough for CI: nothing it sends
leaves the envelope, and each kind of attack is counted under its reason."""

from __future__ import annotations

from typing import List

import pytest

from tools import fuzz_link


# On both backends: MAVSDK decodes what the same checks let in, and its JSON's nulls (a
# NaN or an infinity) must meet the same gates ("attitude: not finite").
@pytest.mark.parametrize("backend", ["pymavlink", "mavsdk"])
def test_hostile_frames_are_refused_or_rejected_and_none_reaches_the_state(backend: str) -> None:
    figures = fuzz_link.campaign(frames=2000, seed=3, backend=backend)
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
    assert figures["worst"]["altitude_relative_m"] <= 500.0


def test_the_report_and_the_exit_status() -> None:
    lines: List[str] = []
    assert (
        fuzz_link.main(["--frames", "300", "--seed", "4", "--scenario-s", "0"], lines.append) == 0
    )
    assert lines[0].startswith("fuzz_link: 300 attack frames")
    assert "values out of the envelope: 0" in lines[0]


def test_the_flood_the_poison_and_the_teleport_leave_the_link_and_the_state_true() -> None:
    found = fuzz_link.scenarios(seconds=4.5)
    assert fuzz_link.scenario_failures(found) == []
    flood = found["flood"]
    assert flood["events"] == ["locked onto autopilot 1/1"]
    assert flood["sent"]["spoofer"] > 5 * flood["sent"]["autopilot"]
    assert flood["refused"]["another address"] > 0
    assert flood["samples"] > 0
    poison = found["poison"]
    assert poison["refused"]["signature: wrong signature"] > 0
    assert poison["autopilot_values_in_state"] > 0
    teleport = found["teleport"]
    assert teleport["sent"]["teleported positions"] > teleport["sent"]["true positions"]
    assert teleport["positions_sampled"] > 0
    assert teleport["positions_off_by_100_m"] == 0
