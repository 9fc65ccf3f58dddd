"""The expert for a frame: BEV on the frame when looking down with a fresh altitude, BEV on
the ground plane when oblique, the baseline near the horizon or without the state; with
hysteresis."""

from __future__ import annotations

import dataclasses

from onboard.config import default_config
from onboard.core.experts import choose_expert

POLICY = default_config().experts  # 15° threshold, 65° for the ground plane, 3° hysteresis
WITHOUT_GROUND = dataclasses.replace(POLICY, ground_plane=False)


def test_nadir_frames_with_an_altitude_go_to_the_bev_expert() -> None:
    choice = choose_expert(2.0, 50.0, None, POLICY)
    assert choice.expert == "bev"
    assert "2.0°" in choice.reason


def test_oblique_frames_go_to_the_ground_plane_up_to_its_limit() -> None:
    oblique = choose_expert(40.0, 50.0, None, POLICY)
    assert (oblique.expert, oblique.view, oblique.route) == ("bev", "ground", "ground")
    assert "40.0° > 15°, ≤ 65°: the ground plane" in oblique.reason
    horizon = choose_expert(70.0, 50.0, None, POLICY)
    assert (horizon.expert, horizon.view, horizon.reason) == (
        "baseline",
        "frame",
        "off-nadir 70.0° > 65°",
    )
    # The ground plane's own hysteresis: it keeps an oblique frame until 68°.
    assert choose_expert(67.0, 50.0, "ground", POLICY).view == "ground"
    assert choose_expert(67.0, 50.0, "baseline", POLICY).expert == "baseline"
    # Off, every oblique frame goes to the baseline, as before the ground plane.
    assert choose_expert(40.0, 50.0, None, WITHOUT_GROUND).expert == "baseline"


def test_oblique_or_unknown_goes_to_the_baseline() -> None:
    assert choose_expert(40.0, 50.0, None, WITHOUT_GROUND).expert == "baseline"
    unknown = choose_expert(None, 50.0, None, POLICY)
    assert (unknown.expert, unknown.reason) == ("baseline", "camera attitude unknown")
    stale = choose_expert(0.0, None, "bev", POLICY)
    assert (stale.expert, stale.reason) == ("baseline", "altitude unknown or stale")


def test_hysteresis_keeps_the_expert_across_the_threshold() -> None:
    angles = [10.0, 16.0, 17.9, 18.5, 16.0, 14.9]
    previous, chosen = None, []
    for angle in angles:
        choice = choose_expert(angle, 50.0, previous, POLICY)
        previous = choice.route
        chosen.append(previous)
    # Leaves the frame only beyond 18°, comes back only at or below 15°.
    assert chosen == ["bev", "bev", "bev", "ground", "ground", "bev"]


def test_on_the_ground_or_landing_goes_to_the_baseline() -> None:
    # A vehicle on the ground reads 0 m or a little below (touchdown: -0.03 m): the frame
    # goes to the baseline with the reason, it never reaches a plan that cannot exist.
    for altitude_m in (-0.03, 0.0, 2.9, float("nan")):
        choice = choose_expert(0.0, altitude_m, "bev", POLICY)
        assert choice.expert == "baseline"
        assert "below the BEV expert's 3 m" in choice.reason
    assert choose_expert(0.0, 3.0, None, POLICY).expert == "bev"


def test_what_a_user_asks_for_a_still() -> None:
    from onboard.core.experts import choose_requested

    assert choose_requested("auto", 40.0, 50.0, POLICY) == choose_expert(40.0, 50.0, None, POLICY)
    # bev: the frame at nadir, the ground plane when oblique, even beyond the service's 65°.
    assert choose_requested("bev", 5.0, 50.0, POLICY).view == "frame"
    assert choose_requested("bev", 70.0, 50.0, POLICY).view == "ground"
    assert choose_requested("baseline", 5.0, 50.0, POLICY).expert == "baseline"
