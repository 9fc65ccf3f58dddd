"""The expert for a frame: BEV only when looking down with a fresh altitude, with hysteresis."""

from __future__ import annotations

from onboard.config import default_config
from onboard.core.experts import choose_expert

POLICY = default_config().experts  # 15° threshold, 3° hysteresis


def test_nadir_frames_with_an_altitude_go_to_the_bev_expert() -> None:
    choice = choose_expert(2.0, 50.0, None, POLICY)
    assert choice.expert == "bev"
    assert "2.0°" in choice.reason


def test_oblique_or_unknown_goes_to_the_baseline() -> None:
    assert choose_expert(40.0, 50.0, None, POLICY).expert == "baseline"
    unknown = choose_expert(None, 50.0, None, POLICY)
    assert (unknown.expert, unknown.reason) == ("baseline", "camera attitude unknown")
    stale = choose_expert(0.0, None, "bev", POLICY)
    assert (stale.expert, stale.reason) == ("baseline", "altitude unknown or stale")


def test_hysteresis_keeps_the_expert_across_the_threshold() -> None:
    angles = [10.0, 16.0, 17.9, 18.5, 16.0, 14.9]
    previous, chosen = None, []
    for angle in angles:
        previous = choose_expert(angle, 50.0, previous, POLICY).expert
        chosen.append(previous)
    # Leaves BEV only beyond 18°, comes back only at or below 15°.
    assert chosen == ["bev", "bev", "bev", "baseline", "baseline", "bev"]


def test_on_the_ground_or_landing_goes_to_the_baseline() -> None:
    # A vehicle on the ground reads 0 m or a little below (touchdown: -0.03 m): the frame
    # goes to the baseline with the reason, it never reaches a plan that cannot exist.
    for altitude_m in (-0.03, 0.0, 2.9, float("nan")):
        choice = choose_expert(0.0, altitude_m, "bev", POLICY)
        assert choice.expert == "baseline"
        assert "below the BEV expert's 3 m" in choice.reason
    assert choose_expert(0.0, 3.0, None, POLICY).expert == "bev"
