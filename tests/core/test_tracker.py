"""onboard.core.tracker: identities on the ground plane, with SciPy's optimal assignment."""

from __future__ import annotations

import math
import random
from dataclasses import replace
from pathlib import Path
from typing import List, Optional, Sequence, Tuple

import numpy as np
import pytest
from scipy.optimize import linear_sum_assignment

from onboard.config import ConfigError, default_config, load_config
from onboard.core.georef import meters_per_degree
from onboard.core.messages import tracks_message
from onboard.core.tracker import GroundMeasurement, TrackerState, mahalanobis2, step
from onboard.sections import TrackerConfig

LAT0, LON0 = 48.5, 9.05
PER_NORTH, PER_EAST = meters_per_degree(LAT0)
CONFIG = TrackerConfig()
FRAME_NS = 100_000_000  # 10 Hz


def at(
    north_m: float,
    east_m: float,
    name: str = "car",
    sigma_m: float = 0.5,
    box: Optional[Tuple[float, float, float, float]] = None,
) -> GroundMeasurement:
    return GroundMeasurement(
        LAT0 + north_m / PER_NORTH, LON0 + east_m / PER_EAST, sigma_m, name, 0.8, box
    )


def box_only(x: float, name: str = "car") -> GroundMeasurement:
    """A detection whose georeferencing was withheld: a 40 × 20 px box at column x."""
    return GroundMeasurement(math.nan, math.nan, math.nan, name, 0.8, (x, 300.0, x + 40.0, 320.0))


def run(
    frames: Sequence[Sequence[GroundMeasurement]], config: TrackerConfig = CONFIG
) -> List[TrackerState]:
    state, states = TrackerState(), []
    for k, measurements in enumerate(frames):
        state = step(state, k * FRAME_NS, measurements, config, linear_sum_assignment)
        states.append(state)
    return states


def plane(state: TrackerState, track_index: int) -> Tuple[float, float]:
    lat, lon = state.position_deg(state.tracks[track_index])
    return (lat - LAT0) * PER_NORTH, (lon - LON0) * PER_EAST


def test_a_car_driving_north_is_one_track_confirmed_on_its_third_frame() -> None:
    rng = random.Random(1)
    frames = [[at(1.0 * k + rng.gauss(0, 0.5), 20.0 + rng.gauss(0, 0.5))] for k in range(50)]
    states = run(frames)  # 10 m/s: 1 m a frame
    assert [s.confirmed() != () for s in states[:3]] == [False, False, True]
    last = states[-1]
    assert len(last.tracks) == 1
    track = last.tracks[0]
    assert track.track_id == 1
    assert track.frames_seen == 50
    assert track.speed_mps == pytest.approx(10.0, abs=1.0)
    north, east = plane(last, 0)
    assert north == pytest.approx(49.0, abs=1.0)
    assert east == pytest.approx(20.0, abs=1.0)
    assert track.first_seen_ns == 0
    assert track.last_seen_ns == 49 * FRAME_NS


def test_two_cars_passing_in_opposite_lanes_keep_their_identities() -> None:
    rng = random.Random(2)
    frames = []
    for k in range(60):  # 15 m/s each way, lanes 3.5 m apart, they pass at frame 30
        a = at(-45.0 + 1.5 * k + rng.gauss(0, 0.4), 0.0 + rng.gauss(0, 0.4))
        b = at(45.0 - 1.5 * k + rng.gauss(0, 0.4), 3.5 + rng.gauss(0, 0.4))
        frames.append([a, b] if k % 2 else [b, a])  # the detector's order means nothing
    last = run(frames)[-1]
    assert sorted(t.track_id for t in last.tracks) == [1, 2]
    for index, track in enumerate(last.tracks):
        _, east = plane(last, index)
        lane = 0.0 if track.state[2] > 0 else 3.5
        assert east == pytest.approx(lane, abs=1.0), track.track_id
    first = {t.track_id: t.state[2] > 0 for t in run(frames[:5])[-1].tracks}
    assert {t.track_id: t.state[2] > 0 for t in last.tracks} == first


def test_a_box_that_flickers_for_one_frame_never_becomes_a_track() -> None:
    frames: List[List[GroundMeasurement]] = [[at(0.0, 0.0)] for _ in range(10)]
    frames[3] = [at(0.0, 0.0), at(40.0, 40.0)]  # one false box, far from the car
    states = run(frames)
    assert states[3].next_id == 3  # it was a tentative track …
    assert all(t.track_id != 2 for s in states for t in s.confirmed())
    assert [t.track_id for t in states[-1].tracks] == [1]  # … ended when its window failed
    assert states[-1].ended == 1


def test_an_unseen_track_coasts_then_ends_after_its_time() -> None:
    config = TrackerConfig(end_after_s=1.0)
    seen = [[at(2.0 * k, 0.0)] for k in range(10)]  # 20 m/s north for a second
    states = run(seen + [[] for _ in range(15)], config)
    coasting = states[14]  # half a second unseen: still there, carried forward
    assert len(coasting.tracks) == 1
    north, _ = plane(coasting, 0)
    assert north == pytest.approx(28.0, abs=2.0)
    assert coasting.tracks[0].last_seen_ns == 9 * FRAME_NS
    assert len(states[19].tracks) == 1  # a second unseen exactly: not yet more
    assert states[20].tracks == ()  # more than a second unseen
    assert states[20].ended == 1


def test_vehicles_vote_on_their_class_and_people_are_never_vehicles() -> None:
    names = ["car", "van", "car", "car", "van", "car"]
    frames = [[at(0.0, 0.0, name), at(0.3, 0.3, "person")] for name in names]
    last = run(frames)[-1]
    by_class = sorted((t.class_name, t.frames_seen) for t in last.tracks)
    assert by_class == [("car", 6), ("person", 6)]
    car = next(t for t in last.tracks if t.class_name == "car")
    assert dict(car.votes) == pytest.approx({"car": 0.8 * 4, "van": 0.8 * 2})


def test_far_measurements_are_gated_out_and_start_their_own_track() -> None:
    frames = [[at(0.0, 0.0)], [at(0.0, 0.0)], [at(30.0, 0.0)]]
    last = run(frames)[-1]
    assert len(last.tracks) == 2
    assert sorted(t.frames_seen for t in last.tracks) == [1, 2]


def test_the_same_frames_give_the_same_tracks() -> None:
    rng = random.Random(3)
    frames = [
        [
            at(rng.uniform(0, 50), rng.uniform(0, 50), rng.choice(["car", "person"]))
            for _ in range(8)
        ]
        for _ in range(20)
    ]
    one, two = run(frames)[-1], run(frames)[-1]
    assert [t.track_id for t in one.tracks] == [t.track_id for t in two.tracks]
    for a, b in zip(one.tracks, two.tracks):
        assert np.array_equal(a.state, b.state)
        assert np.array_equal(a.covariance, b.covariance)


def test_a_frame_older_than_the_last_is_refused_and_nan_is_no_measurement() -> None:
    state = step(TrackerState(), 5 * FRAME_NS, [at(0.0, 0.0)], CONFIG, linear_sum_assignment)
    with pytest.raises(ValueError, match="older than the tracker's last"):
        step(state, 4 * FRAME_NS, [at(0.0, 0.0)], CONFIG, linear_sum_assignment)
    nan = GroundMeasurement(math.nan, LON0, 0.5, "car", 0.9)
    infinite = GroundMeasurement(LAT0, LON0, math.inf, "car", 0.9)
    after = step(state, 6 * FRAME_NS, [nan, infinite], CONFIG, linear_sum_assignment)
    assert len(after.tracks) == 1
    assert after.tracks[0].frames_seen == 1


def test_the_plane_is_continuous_across_the_antimeridian() -> None:
    east = GroundMeasurement(10.0, 179.99999, 0.5, "car", 0.9)
    west = GroundMeasurement(10.0, -179.99999, 0.5, "car", 0.9)  # 2.2 m further east
    state = step(TrackerState(), 0, [east], CONFIG, linear_sum_assignment)
    state = step(state, FRAME_NS, [west], CONFIG, linear_sum_assignment)
    assert len(state.tracks) == 1
    lat, lon = state.position_deg(state.tracks[0])
    assert lat == pytest.approx(10.0, abs=1e-6)
    assert abs(lon) == pytest.approx(180.0, abs=2e-5)


def test_a_configuration_that_cannot_confirm_is_one_line(tmp_path: Path) -> None:
    path = tmp_path / "onboard.toml"
    path.write_text("[tracker]\nconfirm_hits = 6\n")
    with pytest.raises(ConfigError) as refused:
        load_config(path)
    message = str(refused.value)
    assert message == f"{path}: tracker.confirm_hits must be at most confirm_window (5), got 6"
    assert "\n" not in message
    assert default_config().tracker == CONFIG


def test_a_track_continues_in_the_image_while_georeferencing_is_withheld() -> None:
    """Ground, then boxes only (an unsynchronised clock, say), then ground again: one identity."""
    frames: List[List[GroundMeasurement]] = []
    for k in range(30):  # 5 m/s north; the box drifts 4 px a frame
        box = (100.0 + 4 * k, 300.0, 140.0 + 4 * k, 320.0)
        if 10 <= k < 20:
            frames.append([GroundMeasurement(math.nan, math.nan, math.nan, "car", 0.8, box)])
        else:
            frames.append([at(0.5 * k, 0.0, box=box)])
    states = run(frames)
    assert {t.track_id for s in states for t in s.tracks} == {1}
    assert states[15].tracks[0].space == "image"
    assert states[15].tracks[0].confirmed
    assert states[15].tracks[0].on_ground  # its ground state coasts meanwhile
    last = states[-1].tracks[0]
    assert last.space == "ground"
    assert last.frames_seen == 30
    north, _ = plane(states[-1], 0)
    assert north == pytest.approx(14.5, abs=1.0)


def test_an_oblique_object_is_tracked_by_its_box_and_grounded_when_it_can_be() -> None:
    frames = [[box_only(200.0 + 3 * k)] for k in range(8)] + [
        [at(0.0, 0.0, box=(224.0, 300.0, 264.0, 320.0))]
    ]
    states = run(frames)
    early = states[5].tracks[0]
    assert early.confirmed
    assert early.space == "image"
    assert not early.on_ground
    assert all(math.isnan(v) for v in states[5].position_deg(early))
    assert states[5].origin_deg is None  # nothing georeferenced yet
    last = states[-1].tracks[0]
    assert last.track_id == early.track_id
    assert last.on_ground
    assert last.space == "ground"
    assert states[-1].position_deg(last) == pytest.approx((LAT0, LON0))


def test_a_person_box_never_continues_a_vehicle_in_the_image() -> None:
    frames = [[box_only(200.0)], [box_only(200.0)], [box_only(201.0, "person")]]
    last = run(frames)[-1]
    assert sorted((t.class_name, t.frames_seen) for t in last.tracks) == [("car", 2), ("person", 1)]


def test_the_distances_of_all_pairs_at_once_are_each_pairs_own() -> None:
    """The closed-form 2 × 2 inverse against numpy's solver, pair by pair."""
    rng = np.random.default_rng(4)
    tracks = []
    for k in range(5):
        half = rng.normal(size=(4, 4))
        state = step(TrackerState(), 0, [at(float(k), 0.0)], CONFIG, linear_sum_assignment)
        tracks.append(replace(state.tracks[0], covariance=half @ half.T + np.eye(4)))
    points = rng.normal(scale=5.0, size=(7, 2))
    sigmas = rng.uniform(0.2, 3.0, size=7)
    together = mahalanobis2(
        np.array([t.state[:2] for t in tracks]),
        np.array([t.covariance[:2, :2] for t in tracks]),
        points,
        sigmas,
    )
    assert together.shape == (5, 7)
    for i, track in enumerate(tracks):
        for j in range(7):
            y = points[j] - track.state[:2]
            s = track.covariance[:2, :2] + np.eye(2) * sigmas[j] ** 2
            assert together[i, j] == pytest.approx(float(y @ np.linalg.solve(s, y)), rel=1e-9)


def test_a_track_whose_car_goes_unseen_never_takes_its_neighbours_detection() -> None:
    """Two cars 3 m apart; the first goes unseen. The optimal assignment of the cost matrix
    alone makes as many pairs as it can: the unseen car's track would take the neighbour's
    detection, and the neighbour's track nothing. The gated one leaves it alone."""
    both = [[at(0.0, 0.0, sigma_m=2.0), at(0.0, 3.0, sigma_m=2.0)] for _ in range(6)]
    one = [[at(0.0, 3.0, sigma_m=2.0)] for _ in range(4)]
    states = run([*both, *one])
    first, second = states[5].tracks
    for state in states[6:]:
        assert state.assigned == (second.track_id,)
        coasting = next(t for t in state.tracks if t.track_id == first.track_id)
        assert coasting.last_seen_ns == 5 * FRAME_NS


def test_gated_assignment_prefers_no_pair_to_a_chain_of_worse_ones() -> None:
    from onboard.core.tracker import gated_assignment

    # Row 0's own column is gone; making pairs for both rows would cost 8 + 8.
    cost = np.array([[8.0, 20.0], [0.1, 8.0]])
    rows, cols = gated_assignment(cost, 13.8, linear_sum_assignment)
    assert dict(zip(rows.tolist(), cols.tolist())) == {1: 0}
    # Each other's only candidates: a pair at once, as the solver would make it.
    rows, cols = gated_assignment(np.array([[1.0, 99.0], [99.0, 2.0]]), 13.8, linear_sum_assignment)
    assert dict(zip(rows.tolist(), cols.tolist())) == {0: 0, 1: 1}


def test_a_car_box_and_a_van_box_on_one_vehicle_are_one_measurement() -> None:
    car = (100.0, 100.0, 140.0, 120.0)
    van = (99.0, 99.0, 142.0, 121.0)
    frames = [
        [
            replace(at(0.0, 0.0, "car", box=car), score=0.7),
            replace(at(0.2, 0.1, "van", box=van), score=0.6),
        ]
        for _ in range(5)
    ]
    states = run(frames)
    assert len(states[-1].tracks) == 1
    track = states[-1].tracks[0]
    assert states[-1].assigned == (track.track_id, track.track_id)
    assert track.class_name == "car"
    # A person beside a car is not the car's.
    mixed = step(
        TrackerState(),
        0,
        [at(0.0, 0.0, "car", box=car), at(0.0, 0.5, "person", box=(110.0, 105.0, 118.0, 115.0))],
        CONFIG,
        linear_sum_assignment,
    )
    assert len(mixed.tracks) == 2


def test_a_coasting_track_takes_no_box_and_no_detection_far_from_it() -> None:
    """A car seen for 5 frames, then unseen: a car at its last box two seconds later (the
    next one of its lane) and one 8 m from its prediction both start tracks of their own."""
    box = (100.0, 100.0, 140.0, 120.0)
    seen = [[at(0.0, 0.0, box=box)] for _ in range(5)]
    gap: List[List[GroundMeasurement]] = [[] for _ in range(20)]
    later = [[box_only(100.0)], [at(8.0, 0.0, box=(300.0, 100.0, 340.0, 120.0))]]
    states = run([*seen, *gap, *later])
    first = states[4].tracks[0].track_id
    assert states[-2].assigned[0] != first
    assert states[-1].assigned[0] != first


def test_a_box_cut_by_the_frames_edge_is_trusted_less() -> None:
    from onboard.core.tracker import cut_by_edge, measurement_sigmas_m

    boxes = np.array([(100.0, 100.0, 140.0, 120.0), (1250.0, 100.0, 1280.0, 120.0)])
    edge = cut_by_edge(boxes, (1280, 720))
    inside, cut = measurement_sigmas_m(np.array([0.8, 0.8]), edge, CONFIG)
    assert inside == CONFIG.min_sigma_m  # georeferencing's error is the frame's, not its own
    assert cut == CONFIG.edge_sigma_m
    shared = replace(CONFIG, georef_sigma_share=1.0)
    assert measurement_sigmas_m(np.array([0.8]), None, shared)[0] == 0.8
    assert measurement_sigmas_m(np.array([0.1]), None, shared)[0] == CONFIG.min_sigma_m
    # A box 20 m corner to corner (two cars of a queue in one box): its centre wanders.
    big, small, unknown = measurement_sigmas_m(
        np.full(3, 0.8), None, CONFIG, np.array([20.0, 2.0, np.nan])
    )
    assert big == pytest.approx(20.0 * CONFIG.box_sigma_share)
    assert small == unknown == CONFIG.min_sigma_m


def test_two_tracks_on_one_object_become_the_older_one() -> None:
    """A person and, for two frames, its shadow (a second box 0.6 m away, apart in the
    image): the second track would take the person's detection in turn with the first."""
    person = (100.0, 100.0, 104.0, 104.0)
    shadow = (106.0, 101.0, 110.0, 105.0)
    frames = [[at(0.0, 0.0, "person", box=person)] for _ in range(4)]
    frames += [[at(0.0, 0.0, "person", box=person), at(0.0, 0.6, "person", box=shadow)]] * 3
    frames += [[at(0.0, 0.3 * (k % 2), "person", box=person)] for k in range(10)]
    states = run(frames, replace(CONFIG, confirm_hits=1))
    first = states[0].tracks[0].track_id
    assert {t.track_id for t in states[-1].tracks} == {first}
    assert all(s.assigned[0] == first for s in states)


def test_near_pairs_are_every_pair_within_reach() -> None:
    """The sorted search finds what comparing all pairs finds (ties, repeats, none)."""
    from onboard.core.tracker import near_pairs

    rng = np.random.default_rng(3)
    for a, b, reach in [
        (rng.uniform(0, 50, 40), rng.uniform(0, 50, 30), 2.0),
        (np.round(rng.uniform(0, 5, 20)), np.round(rng.uniform(0, 5, 25)), 1.0),
        (np.zeros(3), np.full(4, 10.0), 1.0),
        (np.zeros(0), np.ones(2), 1.0),
    ]:
        rows, cols = near_pairs(a, b, reach)
        expected = set(zip(*(v.tolist() for v in np.nonzero(np.abs(a[:, None] - b) <= reach))))
        assert set(zip(rows.tolist(), cols.tolist())) == expected
        assert len(rows) == len(expected)
        assert (np.diff(rows) >= 0).all()


def test_the_sparse_gated_assignment_is_the_dense_one() -> None:
    """Candidate pairs alone, the pairs not listed ruled out, give the dense cost's
    assignment."""
    from onboard.core.tracker import gated_assignment, gated_pairs

    rng = np.random.default_rng(5)
    for _ in range(50):
        cost = rng.uniform(0.0, 30.0, (rng.integers(1, 9), rng.integers(1, 9)))
        rows, cols = np.nonzero(cost < 25.0)  # some pairs never candidates
        dense = np.where(cost < 25.0, cost, 1e9)
        expected = gated_assignment(dense, 13.8, linear_sum_assignment)
        found = gated_pairs(rows, cols, cost[rows, cols], 13.8, linear_sum_assignment)
        assert sorted(zip(*(v.tolist() for v in found))) == sorted(
            zip(*(v.tolist() for v in expected))
        )


def test_a_coasting_track_does_not_take_the_detection_of_a_track_seen_a_frame_ago() -> None:
    """Car A, followed frame by frame, brakes at 4 m/s² (its filter's prediction runs
    ahead of it); track B, beside it, lost its car and coasts past with a covariance
    that makes anything near close in Mahalanobis terms. A's detections stay A's (in one
    assignment of all tracks, B took them from the braking frames on)."""

    def braking_north_m(k: int) -> float:  # 10 m/s, braking from the 10th frame
        t_s = k * 0.1
        braking_s = min(max(t_s - 1.0, 0.0), 2.5)
        return 10.0 * min(t_s, 1.0) + 10.0 * braking_s - 2.0 * braking_s**2

    frames = [
        [at(braking_north_m(k), 0.0)] + ([at(-6.0 + 1.0 * k, 2.0)] if k < 8 else [])
        for k in range(40)
    ]
    states = run(frames)
    first = states[8].assigned[0]
    assert all(state.assigned == (first,) for state in states[8:])


def test_a_tracks_published_sigma_holds_the_frames_georeferencing_error() -> None:
    """The filter leaves georeferencing's common error out (the track follows the
    detections); the published 1-σ adds it back."""
    from onboard.core.messages import track_records

    states = run([[at(0.0, 0.0, sigma_m=4.0)] for _ in range(10)])
    record = track_records(states[-1], 9 * FRAME_NS)[0]
    track = states[-1].tracks[0]
    filter_sigma = math.sqrt(np.linalg.eigvalsh(track.covariance[:2, :2]).max())
    assert filter_sigma < 1.0
    assert track.georef_sigma_m == 4.0
    assert record["sigma_m"] == pytest.approx(math.hypot(filter_sigma, 4.0))


def test_a_parked_car_seen_again_after_a_minute_is_its_old_track() -> None:
    """A survey's next lane: the car unseen for 60 s (far past end_after_s) is remembered
    where it stood, out of the published tracks, and its detection gets its identity
    back; a driving car is not remembered, and memory ends after remember_s."""
    parked = [[at(0.0, 0.0), at(40.0 + 1.0 * k, 10.0)] for k in range(10)]
    gone: List[List[GroundMeasurement]] = [[] for _ in range(600)]
    states = run([*parked, *gone, [at(0.4, -0.3)], [at(0.4, -0.3)]])
    car, driving = states[9].tracks[0].track_id, states[9].tracks[1].track_id
    away = states[9 + 100]
    assert [t.track_id for t in away.tracks] == [car]
    assert away.tracks[0].remembered
    assert away.confirmed() == ()
    message = tracks_message("uav", 109, 109 * FRAME_NS, "bev", away)
    assert (message["tracks"], message["tentative"], message["remembered"]) == ([], 0, 1)
    assert states[-1].assigned == (car,)
    assert [t.track_id for t in states[-1].confirmed()] == [car]
    assert states[-1].tracks[0].frames_seen == 12
    assert driving not in [t.track_id for t in states[-1].tracks]

    forgetful = replace(CONFIG, remember_s=30.0)
    states = run([*parked, *gone, [at(0.4, -0.3)]], forgetful)
    assert states[-1].assigned != (car,)


def test_a_second_box_beside_a_seen_track_starts_none() -> None:
    """A person entering the frame: a second box on them, 0.8 m from their track's
    filtered position and too little over the first to be its duplicate, is that
    track's object (its id), not a new track that drifts apart and takes the person's
    detection in turn."""
    person = (100.0, 100.0, 120.0, 118.0)
    second = (112.0, 99.0, 133.0, 119.0)  # 40 % of the smaller box: not a duplicate
    frames = [[at(0.0, 0.0, "person", box=person)] for _ in range(4)]
    frames += [[at(0.0, 0.0, "person", box=person), at(0.0, 0.8, "person", box=second)]] * 3
    states = run(frames)
    first = states[0].tracks[0].track_id
    assert all(len(s.tracks) == 1 for s in states)
    assert all(set(s.assigned) == {first} for s in states)
