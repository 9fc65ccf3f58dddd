"""Tracks on the ground: one identity per object over time, from georeferenced detections.

Each detection with a ground position is a measurement in a local tangent
plane — metres north and east of an origin fixed at the first measurement —
with its 1-σ from georeferencing (floored: a box's centre is not the
object's). Every track is a constant-velocity Kalman filter (white-noise
acceleration). A frame's measurements are associated with the tracks by the
Mahalanobis distance of each to each track's predicted position, gated by
the χ² quantile with two degrees of freedom, and solved as one optimal
assignment. The solver is an argument (the service passes SciPy's
``linear_sum_assignment``): a well-kept implementation, not one of ours, and
this module stays numpy only.

A new track is tentative; it is confirmed once it was seen in ``N`` of its
last ``M`` frames (and stays confirmed), coasts on its prediction while
unseen, and ends once unseen for longer than ``end_after_ns``; a tentative
track whose window of ``M`` frames holds fewer than ``N`` hits ends at once
(a box that flickered for one frame never becomes a track). Vehicles (car,
van, truck) associate with each other — one frame's van is the next one's
car — and never with people; the track's class is the score-weighted vote
of its detections. The experts' outputs are measurements alike, so an
identity survives the switch between the BEV and the baseline expert.

Pure: the state is a value, :func:`step` returns the next one; time is an
argument (integer nanoseconds of the frames' exposure).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Callable, Dict, List, Optional, Sequence, Tuple

import numpy as np
from numpy.typing import NDArray

from onboard.core.georef import meters_per_degree

FloatArray = NDArray[np.float64]
#: An optimal linear assignment: cost matrix (rows × columns) → (rows, columns) chosen.
Assign = Callable[[FloatArray], Tuple[Sequence[int], Sequence[int]]]

#: Classes that may be one object seen differently from frame to frame.
VEHICLE_CLASSES = ("car", "van", "truck")
#: The cost of a pair the gate rules out: above every gated cost, finite for the solver.
_FORBIDDEN = 1e9


@dataclass(frozen=True)
class TrackerConfig:
    """How tracks are made, kept and ended."""

    confirm_hits: int = 3  # N: seen in N …
    confirm_window: int = 5  # … of the last M frames
    end_after_ns: int = 3_000_000_000
    gate_chi2: float = 13.8  # χ² with 2 degrees of freedom, 99.9 %
    acceleration_sigma_mps2: float = 2.0  # the white-noise acceleration of the model
    min_sigma_m: float = 0.5  # floor of a measurement's 1-σ
    initial_speed_sigma_mps: float = 8.0  # a new track's speed, unknown: 1-σ per axis

    def __post_init__(self) -> None:
        if not 1 <= self.confirm_hits <= self.confirm_window:
            raise ValueError(
                f"confirm_hits {self.confirm_hits} must be between 1 and confirm_window "
                f"{self.confirm_window}"
            )
        for name in ("end_after_ns", "gate_chi2", "acceleration_sigma_mps2", "min_sigma_m"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be positive, got {getattr(self, name)}")


@dataclass(frozen=True)
class GroundMeasurement:
    """One detection on the ground: where, how sure, what."""

    lat_deg: float
    lon_deg: float
    sigma_m: float  # 1-σ horizontal, from georeferencing
    class_name: str
    score: float


@dataclass(frozen=True)
class Track:
    """One object's identity and its filter: ``state`` is north, east (m, in the
    tracker's plane) and their rates (m/s) at ``t_ns``; ``covariance`` 4 × 4."""

    track_id: int
    state: FloatArray
    covariance: FloatArray
    t_ns: int
    first_seen_ns: int
    last_seen_ns: int
    frames_seen: int
    hits: Tuple[bool, ...]  # the last confirm_window frames, newest last
    confirmed: bool
    votes: Tuple[Tuple[str, float], ...]  # class → sum of its detections' scores
    best_score: float

    @property
    def class_name(self) -> str:
        """The class of the largest vote (ties: the first seen)."""
        return max(self.votes, key=lambda vote: vote[1])[0]

    @property
    def speed_mps(self) -> float:
        return float(math.hypot(self.state[2], self.state[3]))


@dataclass(frozen=True)
class TrackerState:
    """Every live track, the plane's origin and the next identity to give."""

    origin_deg: Optional[Tuple[float, float]] = None
    tracks: Tuple[Track, ...] = ()
    next_id: int = 1
    t_ns: Optional[int] = None
    ended: int = field(default=0)  # tracks ended so far

    def position_deg(self, track: Track) -> Tuple[float, float]:
        """A track's latitude and longitude (from the plane's origin)."""
        assert self.origin_deg is not None  # a track exists only once an origin does
        lat0, lon0 = self.origin_deg
        per_north, per_east = meters_per_degree(lat0)
        lon = lon0 + float(track.state[1]) / per_east
        return lat0 + float(track.state[0]) / per_north, (lon + 180.0) % 360.0 - 180.0

    def confirmed(self) -> Tuple[Track, ...]:
        return tuple(t for t in self.tracks if t.confirmed)


def _group(class_name: str) -> str:
    return "vehicle" if class_name in VEHICLE_CLASSES else class_name


def _to_plane(origin: Tuple[float, float], lat_deg: float, lon_deg: float) -> Tuple[float, float]:
    per_north, per_east = meters_per_degree(origin[0])
    east_deg = (lon_deg - origin[1] + 180.0) % 360.0 - 180.0  # across the antimeridian
    return (lat_deg - origin[0]) * per_north, east_deg * per_east


def predict(track: Track, t_ns: int, config: TrackerConfig) -> Track:
    """The track's state and covariance carried to ``t_ns`` (constant velocity)."""
    dt = (t_ns - track.t_ns) / 1e9
    if dt <= 0.0:
        return track
    f = np.eye(4)
    f[0, 2] = f[1, 3] = dt
    q_pos, q_cross, q_vel = dt**4 / 4.0, dt**3 / 2.0, dt**2
    block = np.array([[q_pos, q_cross], [q_cross, q_vel]]) * config.acceleration_sigma_mps2**2
    q = np.zeros((4, 4))
    q[np.ix_([0, 2], [0, 2])] = block
    q[np.ix_([1, 3], [1, 3])] = block
    return replace(
        track,
        state=f @ track.state,
        covariance=f @ track.covariance @ f.T + q,
        t_ns=t_ns,
    )


def _innovation(track: Track, z: FloatArray, sigma_m: float) -> Tuple[FloatArray, FloatArray]:
    """(z − Hx, S = HPHᵀ + R) of a position measurement."""
    return z - track.state[:2], track.covariance[:2, :2] + np.eye(2) * sigma_m**2


def mahalanobis2(track: Track, z: FloatArray, sigma_m: float) -> float:
    """The squared Mahalanobis distance of a measurement to the track's position."""
    y, s = _innovation(track, z, sigma_m)
    return float(y @ np.linalg.solve(s, y))


def _update(track: Track, z: FloatArray, sigma_m: float) -> Tuple[FloatArray, FloatArray]:
    y, s = _innovation(track, z, sigma_m)
    gain = track.covariance[:, :2] @ np.linalg.inv(s)
    covariance = (np.eye(4) - gain @ np.eye(2, 4)) @ track.covariance
    return track.state + gain @ y, (covariance + covariance.T) / 2.0


def _vote(
    votes: Tuple[Tuple[str, float], ...], name: str, score: float
) -> Tuple[Tuple[str, float], ...]:
    tally: Dict[str, float] = dict(votes)
    tally[name] = tally.get(name, 0.0) + score
    return tuple(tally.items())


def step(
    state: TrackerState,
    t_ns: int,
    measurements: Sequence[GroundMeasurement],
    config: TrackerConfig,
    assign: Assign,
) -> TrackerState:
    """The tracks after one frame exposed at ``t_ns`` with these measurements.

    Frames come in exposure order: a frame older than the last one is refused
    (``ValueError``; the caller counts it) rather than rewinding every filter.
    Measurements with a non-finite position or sigma are not measurements
    and are left out.
    """
    if state.t_ns is not None and t_ns < state.t_ns:
        raise ValueError(f"frame at {t_ns} ns is older than the tracker's last, {state.t_ns} ns")
    usable = [
        m
        for m in measurements
        if math.isfinite(m.lat_deg) and math.isfinite(m.lon_deg) and math.isfinite(m.sigma_m)
    ]
    origin = state.origin_deg
    if origin is None and usable:
        origin = (usable[0].lat_deg, usable[0].lon_deg)
    points = [np.array(_to_plane(origin, m.lat_deg, m.lon_deg)) for m in usable] if origin else []
    sigmas = [max(m.sigma_m, config.min_sigma_m) for m in usable]
    tracks = [predict(t, t_ns, config) for t in state.tracks]

    matched: Dict[int, int] = {}  # track index → measurement index
    if tracks and usable:
        cost = np.full((len(tracks), len(usable)), _FORBIDDEN)
        for i, track in enumerate(tracks):
            group = _group(track.class_name)
            for j, m in enumerate(usable):
                if _group(m.class_name) == group:
                    d2 = mahalanobis2(track, points[j], sigmas[j])
                    if d2 <= config.gate_chi2:
                        cost[i, j] = d2
        rows, cols = assign(cost)
        matched = {int(i): int(j) for i, j in zip(rows, cols) if cost[i, j] <= config.gate_chi2}

    window = config.confirm_window
    kept: List[Track] = []
    ended = state.ended
    for i, track in enumerate(tracks):
        if i in matched:
            j = matched[i]
            m = usable[j]
            x, p = _update(track, points[j], sigmas[j])
            track = replace(
                track,
                state=x,
                covariance=p,
                last_seen_ns=t_ns,
                frames_seen=track.frames_seen + 1,
                hits=(*track.hits, True)[-window:],
                votes=_vote(track.votes, m.class_name, m.score),
                best_score=max(track.best_score, m.score),
            )
        else:
            track = replace(track, hits=(*track.hits, False)[-window:])
        confirmed = track.confirmed or sum(track.hits) >= config.confirm_hits
        failed = not confirmed and len(track.hits) == window
        if failed or t_ns - track.last_seen_ns > config.end_after_ns:
            ended += 1
            continue
        kept.append(replace(track, confirmed=confirmed))

    next_id = state.next_id
    speed_var = config.initial_speed_sigma_mps**2
    taken = set(matched.values())
    for j, m in enumerate(usable):
        if j in taken:
            continue
        kept.append(
            Track(
                track_id=next_id,
                state=np.array([points[j][0], points[j][1], 0.0, 0.0]),
                covariance=np.diag([sigmas[j] ** 2, sigmas[j] ** 2, speed_var, speed_var]),
                t_ns=t_ns,
                first_seen_ns=t_ns,
                last_seen_ns=t_ns,
                frames_seen=1,
                hits=(True,),
                confirmed=config.confirm_hits == 1,
                votes=((m.class_name, m.score),),
                best_score=m.score,
            )
        )
        next_id += 1
    return TrackerState(origin, tuple(kept), next_id, t_ns, ended)
