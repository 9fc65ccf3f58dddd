"""Tracks on the ground: one identity per object over time, from georeferenced detections.

Each detection with a ground position is a measurement in a local tangent
plane — metres north and east of an origin fixed at the first measurement —
with its 1-σ from georeferencing, floored (a box's centre is not the
object's; a box the frame's edge cuts is off by up to half the object).
Boxes of one group that mostly cover each other are one measurement (a
detector's per-class suppression leaves a car box and a van box on one
vehicle). Every track is a constant-velocity Kalman filter (white-noise
acceleration). A frame's measurements are associated with the tracks by the
Mahalanobis distance of each to each track's predicted position, gated by
the χ² quantile with two degrees of freedom and by a distance in metres, and
solved as one optimal assignment in which leaving a track or a detection
alone has a price (:func:`gated_assignment`: a pair only where it is cheaper
than none). The solver is an argument (the service passes SciPy's
``linear_sum_assignment``): a well-kept implementation, not one of ours, and
this module stays numpy only.

Where georeferencing is withheld (an oblique frame without a trustworthy
altitude, an unsynchronised clock) a detection is a box only: after the
ground association, the boxes left over are associated with the tracks left
over that were seen in the previous frame, by the overlap (IoU) of each with
the track's box there — at 10 Hz an object moves a fraction of its size
between frames; an older box may be where the next car of a lane is now —
and those tracks continue in image space, marked so (``space == "image"``)
while their ground state coasts. A track born of a box gets its ground state
from the first georeferenced detection that continues it.

A new track is tentative; it is confirmed once it was seen in ``N`` of its
last ``M`` frames with one detection scoring at least ``confirm_min_score``
(and stays confirmed), coasts on its prediction while unseen, and ends once
unseen for longer than ``end_after_ns``; a tentative track whose window of
``M`` frames holds fewer than ``N`` hits ends at once (a box that flickered
for one frame never becomes a track), and a box the frame's edge cuts starts
none. A track closer than ``merge_distance_m`` to an older one of its group
is that one's object and ends. Vehicles (car, van, truck) associate with
each other — one frame's van is the next one's car — and never with people;
the track's class is the score-weighted vote of its detections. The experts'
outputs are measurements alike, so an identity survives the switch between
the BEV and the baseline expert.

Pure: the state is a value, :func:`step` returns the next one; time is an
argument (integer nanoseconds of the frames' exposure). The state holds every
track's filter and history as arrays, one row a track, and :func:`step` works
on all rows at once; the pairs it weighs (a track and a detection, two boxes,
two tracks) are the candidates a sorted search finds (:func:`near_pairs`), not
all n × m of them (a hundred objects: half a millisecond on this project's
2-core VM; four hundred: three times that, not sixteen). :class:`Track` is the
record of one row, made when asked for.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable, Dict, List, Optional, Sequence, Tuple, Union

import numpy as np
from numpy.typing import NDArray

from onboard.core.boxes import iou_matrix, iou_pairs
from onboard.core.classes import VEHICLE_CLASSES
from onboard.core.georef import meters_per_degree
from onboard.sections import TrackerConfig

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
BoolArray = NDArray[np.bool_]
Box = Tuple[float, float, float, float]
#: An optimal linear assignment: cost matrix (rows × columns) → (rows, columns) chosen.
Assign = Callable[[FloatArray], Tuple[Sequence[int], Sequence[int]]]

#: The cost of a pair the gate rules out: above every other cost, finite for the solver.
_FORBIDDEN = 1e9
#: ``met_rank`` of a class a track never met.
NOT_MET = np.iinfo(np.int64).max
#: A box this close to the frame's edge is taken as cut by it.
EDGE_MARGIN_PX = 2.0


def measurement_sigmas_m(
    sigmas_m: FloatArray,
    cut: Optional[BoolArray],
    config: TrackerConfig,
    extent_m: Optional[FloatArray] = None,
) -> FloatArray:
    """Each detection's own ground 1-σ, the filter's measurement noise: the
    ``georef_sigma_share`` of georeferencing's (the rest is common to the frame's
    detections, and slow: see :class:`~onboard.sections.TrackerConfig`), at least
    ``min_sigma_m`` (a box's centre is not the object's), at least ``box_sigma_share``
    of the box's size on the ground (``extent_m``), and at least ``edge_sigma_m`` for a
    box the frame's edge cuts (``cut``: its centre is then off the object's by up to
    half the object's length, the same way frame after frame — a bias the filter must
    not trust as it trusts a whole box). NaN stays NaN: no ground position."""
    given = np.asarray(sigmas_m, dtype=np.float64)
    # NaN and ∞ stay as they are (no ground position): ∞ × 0 would be NaN with a warning.
    own = np.multiply(given, config.georef_sigma_share, out=given.copy(), where=np.isfinite(given))
    floored = np.maximum(own, config.min_sigma_m)
    if extent_m is not None:  # a box's centre wanders with its size (NaN: size unknown)
        wander = np.nan_to_num(np.asarray(extent_m, dtype=np.float64) * config.box_sigma_share)
        floored = np.maximum(floored, wander)
    if cut is None:
        return floored
    edged: FloatArray = np.where(cut, np.maximum(floored, config.edge_sigma_m), floored)
    return edged


def cut_by_edge(boxes_xyxy: FloatArray, size_wh: Tuple[int, int]) -> BoolArray:
    """Which boxes the frame's edge cuts (within ``EDGE_MARGIN_PX`` of it)."""
    boxes = np.asarray(boxes_xyxy, dtype=np.float64).reshape(-1, 4)
    width, height = size_wh
    cut: BoolArray = (
        (boxes[:, 0] <= EDGE_MARGIN_PX)
        | (boxes[:, 1] <= EDGE_MARGIN_PX)
        | (boxes[:, 2] >= width - EDGE_MARGIN_PX)
        | (boxes[:, 3] >= height - EDGE_MARGIN_PX)
    )
    return cut


@dataclass(frozen=True)
class GroundMeasurement:
    """One detection: where on the ground and how sure (NaN where georeferencing was
    withheld), what, and its box in the image (native pixels, x1 y1 x2 y2)."""

    lat_deg: float
    lon_deg: float
    sigma_m: float  # 1-σ horizontal, from georeferencing
    class_name: str
    score: float
    box_xyxy: Optional[Box] = None

    @property
    def on_ground(self) -> bool:
        return all(math.isfinite(v) for v in (self.lat_deg, self.lon_deg, self.sigma_m))


@dataclass(frozen=True)
class Measurements:
    """A frame's detections as arrays (K rows): latitude, longitude and 1-σ (NaN where
    georeferencing was withheld), class, score, box (NaN where there is none), and
    whether the frame's edge cuts the box (``cut``; None: none is)."""

    lat_deg: FloatArray
    lon_deg: FloatArray
    sigma_m: FloatArray
    class_names: Tuple[str, ...]
    scores: FloatArray
    boxes_xyxy: FloatArray
    cut: Optional[BoolArray] = None
    #: Each box's size on the ground (its diagonal, m; NaN: unknown); None: none known.
    extent_m: Optional[FloatArray] = None

    @classmethod
    def of(cls, measurements: Sequence[GroundMeasurement]) -> Measurements:
        nan_box = (math.nan,) * 4
        return cls(
            np.array([m.lat_deg for m in measurements], dtype=np.float64),
            np.array([m.lon_deg for m in measurements], dtype=np.float64),
            np.array([m.sigma_m for m in measurements], dtype=np.float64),
            tuple(m.class_name for m in measurements),
            np.array([m.score for m in measurements], dtype=np.float64),
            np.array([m.box_xyxy or nan_box for m in measurements], dtype=np.float64).reshape(
                -1, 4
            ),
        )

    def __len__(self) -> int:
        return len(self.class_names)

    @property
    def on_ground(self) -> BoolArray:
        on: BoolArray = (
            np.isfinite(self.lat_deg) & np.isfinite(self.lon_deg) & np.isfinite(self.sigma_m)
        )
        return on

    @property
    def boxed(self) -> BoolArray:
        has: BoolArray = np.isfinite(self.boxes_xyxy).all(axis=1)
        return has


@dataclass(frozen=True)
class Track:
    """One object's identity and its filter: ``state`` is north, east (m, in the
    tracker's plane) and their rates (m/s) at ``t_ns`` (NaN for a track only ever
    seen as a box); ``covariance`` 4 × 4; ``space`` says how it was last seen,
    "ground" or "image"."""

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
    space: str = "ground"
    box_xyxy: Optional[Box] = None
    #: Georeferencing's 1-σ of its last detection on the ground (NaN: none): the error
    #: common to that frame's detections, which the filter leaves out.
    georef_sigma_m: float = math.nan
    #: Ended unseen while standing still, and remembered where it stood (not published).
    remembered: bool = False

    @property
    def on_ground(self) -> bool:
        """Whether the track has a ground state (it had one georeferenced detection)."""
        return bool(np.isfinite(self.state).all())

    @property
    def class_name(self) -> str:
        """The class of the largest vote (ties: the first seen)."""
        return max(self.votes, key=lambda vote: vote[1])[0]

    @property
    def speed_mps(self) -> float:
        return float(math.hypot(self.state[2], self.state[3]))


def _empty(shape: Tuple[int, ...], dtype: type = np.float64) -> NDArray:  # type: ignore[type-arg]
    return np.zeros(shape, dtype=dtype)


@dataclass(frozen=True, eq=False)  # arrays have no truth value: compare the records
class TrackerState:
    """Every live track — one row each in the arrays — the plane's origin, and the next
    identity to give. ``hits`` holds each track's last ``confirm_window`` frames (newest
    last) and ``age`` how many of them it has lived; ``votes`` is its score per class
    of ``vocabulary`` (the classes in the order the tracker first met them), and
    ``met_rank`` when it met each (its frame count then; ``NOT_MET`` for never): the
    vote's tie-break."""

    origin_deg: Optional[Tuple[float, float]] = None
    next_id: int = 1
    t_ns: Optional[int] = None
    ended: int = 0  # tracks ended so far
    #: Per measurement of the last step, the track it continued or started (None: it
    #: had neither a ground position nor a box).
    assigned: Tuple[Optional[int], ...] = ()
    ids: IntArray = field(default_factory=lambda: _empty((0,), np.int64))
    x: FloatArray = field(default_factory=lambda: _empty((0, 4)))
    p: FloatArray = field(default_factory=lambda: _empty((0, 4, 4)))
    first_seen_ns: IntArray = field(default_factory=lambda: _empty((0,), np.int64))
    last_seen_ns: IntArray = field(default_factory=lambda: _empty((0,), np.int64))
    frames_seen: IntArray = field(default_factory=lambda: _empty((0,), np.int64))
    hits: BoolArray = field(default_factory=lambda: _empty((0, 0), np.bool_))
    age: IntArray = field(default_factory=lambda: _empty((0,), np.int64))
    is_confirmed: BoolArray = field(default_factory=lambda: _empty((0,), np.bool_))
    best_score: FloatArray = field(default_factory=lambda: _empty((0,)))
    in_image: BoolArray = field(default_factory=lambda: _empty((0,), np.bool_))
    boxes: FloatArray = field(default_factory=lambda: _empty((0, 4)))
    vocabulary: Tuple[str, ...] = ()
    votes: FloatArray = field(default_factory=lambda: _empty((0, 0)))
    met_rank: IntArray = field(default_factory=lambda: _empty((0, 0), np.int64))
    georef_sigma_m: FloatArray = field(default_factory=lambda: _empty((0,)))
    remembered: BoolArray = field(default_factory=lambda: _empty((0,), np.bool_))

    def __len__(self) -> int:
        return int(self.ids.size)

    def class_index(self) -> IntArray:
        """Each track's class (index in ``vocabulary``): the largest vote, ties to the
        class the track met first."""
        if not self.votes.size:
            return np.zeros(len(self), dtype=np.int64)
        top = self.votes == self.votes.max(axis=1, keepdims=True)
        chosen: IntArray = np.where(top, self.met_rank, NOT_MET).argmin(axis=1)
        return chosen

    def track(self, row: int) -> Track:
        """The record of one row."""
        box = self.boxes[row]
        age = int(self.age[row])
        return Track(
            track_id=int(self.ids[row]),
            state=self.x[row].copy(),
            covariance=self.p[row].copy(),
            t_ns=int(self.t_ns or 0),
            first_seen_ns=int(self.first_seen_ns[row]),
            last_seen_ns=int(self.last_seen_ns[row]),
            frames_seen=int(self.frames_seen[row]),
            hits=tuple(bool(h) for h in self.hits[row, self.hits.shape[1] - age :]),
            confirmed=bool(self.is_confirmed[row]),
            votes=tuple(
                (self.vocabulary[c], float(self.votes[row, c]))
                for c in np.argsort(self.met_rank[row], kind="stable").tolist()
                if self.met_rank[row, c] != NOT_MET
            ),
            best_score=float(self.best_score[row]),
            space="image" if self.in_image[row] else "ground",
            box_xyxy=None
            if not np.isfinite(box).all()
            else (float(box[0]), float(box[1]), float(box[2]), float(box[3])),
            georef_sigma_m=float(self.georef_sigma_m[row]),
            remembered=bool(self.remembered[row]),
        )

    @property
    def tracks(self) -> Tuple[Track, ...]:
        """Every live track's record, oldest first."""
        return tuple(self.track(row) for row in range(len(self)))

    def position_deg(self, track: Track) -> Tuple[float, float]:
        """A track's latitude and longitude (from the plane's origin); NaN for a track
        without a ground state (seen as a box only)."""
        if self.origin_deg is None or not track.on_ground:
            return math.nan, math.nan
        lat, lon = _to_degrees(self.origin_deg, track.state[:1], track.state[1:2])
        return float(lat[0]), float(lon[0])

    def positions_deg(self, rows: IntArray) -> Tuple[FloatArray, FloatArray]:
        """:meth:`position_deg` of these rows at once (NaN where there is no ground
        state)."""
        if self.origin_deg is None:
            nan = np.full(len(rows), np.nan)
            return nan, nan.copy()
        return _to_degrees(self.origin_deg, self.x[rows, 0], self.x[rows, 1])

    @property
    def published(self) -> BoolArray:
        """The rows the outputs show: confirmed, and not only remembered."""
        shown: BoolArray = self.is_confirmed & ~self.remembered
        return shown

    def confirmed(self) -> Tuple[Track, ...]:
        """The records of the published rows."""
        return tuple(self.track(row) for row in np.flatnonzero(self.published))


def _group(class_name: str) -> str:
    return "vehicle" if class_name in VEHICLE_CLASSES else class_name


def _to_plane(origin: Tuple[float, float], lat_deg: FloatArray, lon_deg: FloatArray) -> FloatArray:
    per_north, per_east = meters_per_degree(origin[0])
    east_deg = (lon_deg - origin[1] + 180.0) % 360.0 - 180.0  # across the antimeridian
    plane: FloatArray = np.stack(
        [(lat_deg - origin[0]) * per_north, east_deg * per_east], axis=-1
    ).reshape(-1, 2)
    return plane


def _to_degrees(
    origin: Tuple[float, float], north_m: FloatArray, east_m: FloatArray
) -> Tuple[FloatArray, FloatArray]:
    """Points of the tracker's plane back to latitude and longitude (the inverse of
    :func:`_to_plane`, longitude wrapped to ±180°)."""
    per_north, per_east = meters_per_degree(origin[0])
    lat: FloatArray = origin[0] + np.asarray(north_m) / per_north
    lon: FloatArray = (origin[1] + np.asarray(east_m) / per_east + 180.0) % 360.0 - 180.0
    return lat, lon


def _predict(
    x: FloatArray, p: FloatArray, dt_s: float, config: TrackerConfig
) -> Tuple[FloatArray, FloatArray]:
    """Every track's state and covariance carried ``dt_s`` on (constant velocity)."""
    if dt_s <= 0.0 or not len(x):
        return x, p
    f = np.eye(4)
    f[0, 2] = f[1, 3] = dt_s
    q_pos, q_cross, q_vel = dt_s**4 / 4.0, dt_s**3 / 2.0, dt_s**2
    block = np.array([[q_pos, q_cross], [q_cross, q_vel]]) * config.acceleration_sigma_mps2**2
    q = np.zeros((4, 4))
    q[0::2, 0::2] = q[1::2, 1::2] = block
    moved: FloatArray = x @ f.T
    spread: FloatArray = f @ p @ f.T + q
    return moved, spread


def mahalanobis2(
    positions: FloatArray, covariances: FloatArray, points: FloatArray, sigmas: FloatArray
) -> FloatArray:
    """Squared Mahalanobis distances (tracks × measurements) of measured positions
    (K × 2, their 1-σ K) to the tracks' positions (N × 2, covariances N × 2 × 2)."""
    x = np.asarray(positions, dtype=np.float64).reshape(-1, 2)
    p = np.asarray(covariances, dtype=np.float64).reshape(-1, 2, 2)
    z = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    return mahalanobis2_pairs(x[:, None], p[:, None], z[None], np.asarray(sigmas)[None])


def mahalanobis2_pairs(
    positions: FloatArray, covariances: FloatArray, points: FloatArray, sigmas: FloatArray
) -> FloatArray:
    """:func:`mahalanobis2` of tracks and measurements taken in pairs (positions and
    points ``(..., 2)``, covariances ``(..., 2, 2)``, sigmas ``(...)``, broadcast against
    each other): S = P + σ²I per pair, its 2 × 2 inverse in closed form."""
    r = np.asarray(sigmas, dtype=np.float64) ** 2
    a, b, d = covariances[..., 0, 0] + r, covariances[..., 0, 1], covariances[..., 1, 1] + r
    y0 = points[..., 0] - positions[..., 0]
    y1 = points[..., 1] - positions[..., 1]
    distances: FloatArray = (d * y0**2 - 2.0 * b * y0 * y1 + a * y1**2) / (a * d - b**2)
    return distances


def near_pairs(a: FloatArray, b: FloatArray, reach: float) -> Tuple[IntArray, IntArray]:
    """Every pair (i, j) with ``|a[i] - b[j]| <= reach`` (finite values), ``i``
    ascending: the candidates of a gate, along one axis. Found by sorting ``b`` and
    searching it — O((n + pairs) log n) — where comparing all n × m pairs costs a
    hundred objects ten times as much, every frame."""
    order = np.argsort(b, kind="stable")
    ordered = b[order]
    low = np.searchsorted(ordered, a - reach, side="left")
    counts = np.searchsorted(ordered, a + reach, side="right") - low
    rows = np.repeat(np.arange(a.size, dtype=np.int64), counts)
    starts = np.cumsum(counts) - counts
    at = np.arange(rows.size, dtype=np.int64) + np.repeat(low - starts, counts)
    return rows, order[at].astype(np.int64)


def _update(
    x: FloatArray, p: FloatArray, z: FloatArray, sigmas: FloatArray
) -> Tuple[FloatArray, FloatArray]:
    """Kalman updates of M tracks (x M × 4, p M × 4 × 4) by position measurements."""
    r = sigmas**2
    a, b, d = p[:, 0, 0] + r, p[:, 0, 1], p[:, 1, 1] + r
    det = a * d - b**2
    s_inv = np.stack([np.stack([d, -b], -1), np.stack([-b, a], -1)], -2) / det[:, None, None]
    gain = p[:, :, :2] @ s_inv  # M × 4 × 2
    y = z - x[:, :2]
    updated = x + (gain @ y[:, :, None])[:, :, 0]
    covariance = p - gain @ p[:, :2, :]
    return updated, (covariance + np.swapaxes(covariance, 1, 2)) / 2.0


def _group_codes(names: Sequence[str]) -> IntArray:
    """Each name's group as a number (equal numbers: one group), for comparing all pairs
    at once."""
    codes: Dict[str, int] = {}
    return np.array([codes.setdefault(_group(n), len(codes)) for n in names], dtype=np.int64)


def same_object(
    measurements: Union[Measurements, Sequence[GroundMeasurement]],
    iou: float,
    groups: Optional[IntArray] = None,
) -> Dict[int, int]:
    """Detections that are another's object (index → the one that stands for it): boxes
    of one group (vehicles, or one class; ``groups``: each detection's as a number, from
    the class names where None) that overlap a better-scored one by more than ``iou`` of
    the smaller box. A detector's per-class suppression leaves a car box and a van box
    on one vehicle, or a box on half a truck inside the truck's; the tracker must see
    one measurement, or it makes two tracks of it."""
    found = (
        measurements if isinstance(measurements, Measurements) else Measurements.of(measurements)
    )
    boxed = np.flatnonzero(found.boxed)
    if boxed.size < 2:
        return {}
    boxes = found.boxes_xyxy[boxed]
    codes = _group_codes(found.class_names) if groups is None else np.asarray(groups)
    codes = codes[boxed]
    # Boxes that overlap are closer in x (centre to centre) than the widest is wide, and
    # overlap in y; each pair once (i < j), both ways once found close.
    x1, y1, x2, y2 = boxes.T
    centre_x = (x1 + x2) / 2.0
    i, j = near_pairs(centre_x, centre_x, float(np.maximum(x2 - x1, 0.0).max()))
    candidate = i < j
    i, j = i[candidate], j[candidate]
    candidate = (codes[i] == codes[j]) & (np.minimum(y2[i], y2[j]) > np.maximum(y1[i], y1[j]))
    i, j = i[candidate], j[candidate]
    close = iou_pairs(boxes[i], boxes[j], of_smaller=True) > iou
    if not close.any():
        return {}
    i, j = np.concatenate([i[close], j[close]]), np.concatenate([j[close], i[close]])
    neighbours: Dict[int, List[int]] = {}
    for a, b in zip(*(v.tolist() for v in _lexsorted(i, j))):
        neighbours.setdefault(a, []).append(b)
    scores = found.scores[boxed]
    order = sorted(neighbours, key=lambda a: (-scores[a], a))
    stands_for: Dict[int, int] = {}
    for a in order:
        if int(boxed[a]) in stands_for:
            continue
        for b in neighbours[a]:
            better = (scores[a], -a) > (scores[b], -b)
            if better and int(boxed[b]) not in stands_for:
                stands_for[int(boxed[b])] = int(boxed[a])
    return stands_for


def _lexsorted(first: IntArray, then: IntArray) -> Tuple[IntArray, IntArray]:
    """Pairs sorted by their first index, then their second."""
    order = np.lexsort((then, first))
    return first[order], then[order]


def gated_assignment(cost: FloatArray, gate: float, assign: Assign) -> Tuple[IntArray, IntArray]:
    """The cheapest set of pairs (rows, columns) of ``cost`` at most ``gate`` each, where
    leaving a row or a column alone costs ``gate / 2``: a pair is made only where it is
    cheaper than no pair, and never to match more pairs at the price of breaking good
    ones. (Solving ``cost`` itself would make min(rows, columns) pairs: a track whose
    object went unseen would take its neighbour's detection, and that neighbour's track
    the next one's.)"""
    rows, cols = np.nonzero(np.asarray(cost) <= gate)
    return gated_pairs(rows, cols, cost[rows, cols], gate, assign)


def gated_pairs(
    rows: IntArray, cols: IntArray, cost: FloatArray, gate: float, assign: Assign
) -> Tuple[IntArray, IntArray]:
    """:func:`gated_assignment` of a sparse cost: the candidate pairs ``(rows[k],
    cols[k])``, each once, at ``cost[k]``; a pair not listed is ruled out. A row and a
    column that are each other's only candidates are a pair at once; the rest is solved
    as the usual augmentation: their costs beside a diagonal of the price of a lone row,
    above that of a lone column, and zeros."""
    good = cost <= gate
    rows, cols, cost = rows[good].astype(np.int64), cols[good].astype(np.int64), cost[good]
    if not rows.size:
        return rows, cols
    per_row, per_col = np.bincount(rows)[rows], np.bincount(cols)[cols]
    lone = (per_row == 1) & (per_col == 1)
    pair_rows, pair_cols = rows[lone], cols[lone]
    rest = ~lone
    if rest.any():
        rest_rows, at_row = np.unique(rows[rest], return_inverse=True)
        rest_cols, at_col = np.unique(cols[rest], return_inverse=True)
        n_rows, n_cols = rest_rows.size, rest_cols.size
        augmented = np.full((n_rows + n_cols, n_cols + n_rows), _FORBIDDEN)
        augmented[at_row, at_col] = cost[rest]
        augmented[:n_rows, n_cols:][np.diag_indices(n_rows)] = gate / 2.0
        augmented[n_rows:, :n_cols][np.diag_indices(n_cols)] = gate / 2.0
        augmented[n_rows:, n_cols:] = 0.0
        chosen_rows, chosen_cols = (np.asarray(v, dtype=np.int64) for v in assign(augmented))
        real = (chosen_rows < n_rows) & (chosen_cols < n_cols)
        chosen_rows, chosen_cols = chosen_rows[real], chosen_cols[real]
        good = augmented[chosen_rows, chosen_cols] <= gate
        pair_rows = np.concatenate([pair_rows, rest_rows[chosen_rows[good]]])
        pair_cols = np.concatenate([pair_cols, rest_cols[chosen_cols[good]]])
    return pair_rows, pair_cols


def step(
    state: TrackerState,
    t_ns: int,
    measurements: Union[Measurements, Sequence[GroundMeasurement]],
    config: TrackerConfig,
    assign: Assign,
) -> TrackerState:
    """The tracks after one frame exposed at ``t_ns`` with these measurements.

    Frames come in exposure order: a frame older than the last one is refused
    (``ValueError``; the caller counts it) rather than rewinding every filter.
    A measurement without a finite ground position and sigma is its box only
    (associated in image space); without a box either, it is left out.

    The stages, in order: the frame's measurements on the plane (:func:`_observed`);
    every track carried to the frame (:func:`_carried`); association on the ground
    (:func:`_match_on_ground`), then in the image (:func:`_match_in_image`); the filters
    updated (:func:`_filtered`); the histories, confirmations and ends
    (:func:`_histories`); the new tracks (:func:`_births`); which track each
    measurement went to (:func:`_assigned`); the next state (:func:`_next_state`).
    """
    if state.t_ns is not None and t_ns < state.t_ns:
        raise ValueError(f"frame at {t_ns} ns is older than the tracker's last, {state.t_ns} ns")
    found = (
        measurements if isinstance(measurements, Measurements) else Measurements.of(measurements)
    )
    frame = _observed(state, found, config)
    x, p = _carried(state, t_ns, config)
    track_groups = frame.vocabulary_groups[state.class_index()]
    matched = _match_on_ground(state, frame, x, p, track_groups, config, assign)
    by_ground = matched >= 0
    by_image = _match_in_image(state, frame, matched, by_ground, track_groups, config, assign)
    seen = matched >= 0
    filtered = _filtered(state, frame, x, p, matched, by_ground, by_image, config)
    history = _histories(state, frame, t_ns, filtered.x, matched, seen, track_groups, config)
    births = _births(state, frame, matched, seen, history.keep, history.x, track_groups, config)
    assigned = _assigned(state, frame, matched, seen, history.merged_into, births)
    return _next_state(state, frame, t_ns, filtered, history, births, assigned, config)


@dataclass(frozen=True, eq=False)
class _Observed:
    """A frame's measurements as the tracker uses them."""

    found: Measurements
    #: The classes met so far, in the order first met (the state's, then this frame's).
    vocabulary: Tuple[str, ...]
    vocabulary_groups: IntArray
    #: Each measurement's class (index in ``vocabulary``) and group.
    measured_class: IntArray
    groups: IntArray
    #: Measurement → the better one it duplicates (one object, two boxes).
    duplicates: Dict[int, int]
    usable: BoolArray
    on_ground: BoolArray
    boxed: BoolArray
    #: The plane's origin (the first ground measurement ever), the points on it, and each
    #: measurement's own 1-sigma.
    origin: Optional[Tuple[float, float]]
    points: FloatArray
    sigmas: FloatArray


def _observed(state: TrackerState, found: Measurements, config: TrackerConfig) -> _Observed:
    """The frame's classes in the vocabulary, its duplicates left out, its ground
    measurements on the plane (its origin fixed at the first one ever) with their
    sigmas."""
    count = len(found)
    vocabulary = list(state.vocabulary)
    slots = {name: k for k, name in enumerate(vocabulary)}
    for name in found.class_names:
        if name not in slots:
            slots[name] = len(vocabulary)
            vocabulary.append(name)
    measured_class = np.array([slots[c] for c in found.class_names], dtype=np.int64)
    vocabulary_groups = _group_codes(vocabulary)
    groups = vocabulary_groups[measured_class]
    duplicates = same_object(found, config.duplicate_iou, groups)
    usable = np.ones(count, dtype=bool)
    usable[list(duplicates)] = False
    on_ground = found.on_ground & usable
    origin = state.origin_deg
    if origin is None and on_ground.any():
        first = int(np.flatnonzero(on_ground)[0])
        origin = (float(found.lat_deg[first]), float(found.lon_deg[first]))
    points = (
        _to_plane(origin, found.lat_deg, found.lon_deg)
        if origin is not None
        else np.full((count, 2), np.nan)
    )
    return _Observed(
        found=found,
        vocabulary=tuple(vocabulary),
        vocabulary_groups=vocabulary_groups,
        measured_class=measured_class,
        groups=groups,
        duplicates=duplicates,
        usable=usable,
        on_ground=on_ground,
        boxed=found.boxed,
        origin=origin,
        points=points,
        sigmas=measurement_sigmas_m(found.sigma_m, found.cut, config, found.extent_m),
    )


def _carried(
    state: TrackerState, t_ns: int, config: TrackerConfig
) -> Tuple[FloatArray, FloatArray]:
    """Every track's filter carried to the frame; a remembered track stays where it stood,
    as sure as when it was last seen."""
    dt_s = 0.0 if state.t_ns is None else (t_ns - state.t_ns) / 1e9
    x, p = _predict(state.x, state.p, dt_s, config)
    remembered = state.remembered
    if remembered.any():
        x, p = x.copy(), p.copy()
        x[remembered], p[remembered] = state.x[remembered], state.p[remembered]
    return x, p


def _fresh(state: TrackerState) -> BoolArray:
    """The tracks seen in the last frame."""
    return (state.last_seen_ns == state.t_ns) if len(state) else np.zeros(0, bool)


def _match_on_ground(
    state: TrackerState,
    frame: _Observed,
    x: FloatArray,
    p: FloatArray,
    track_groups: IntArray,
    config: TrackerConfig,
    assign: Assign,
) -> IntArray:
    """Track row → the measurement it continues on the ground (-1: none).

    The Mahalanobis gate, one optimal assignment for the tracks seen in the last frame,
    then one for the others with what is left (a matching cascade of two levels, as
    DeepSORT's): a track that coasted for seconds has a wide covariance, so a small
    Mahalanobis distance to anything near, and would take the detection of an object from
    the track that followed it a frame ago. Last, the remembered tracks take what is left
    within reid_distance_m of where they stood."""
    n = len(state)
    points, sigmas, groups = frame.points, frame.sigmas, frame.groups
    matched = np.full(n, -1, dtype=np.int64)
    fresh = _fresh(state)
    grounded = np.isfinite(x).all(axis=1) if n else np.zeros(0, bool)
    remembered = state.remembered
    free = frame.on_ground.copy()
    levels = (grounded & fresh, grounded & ~fresh & ~remembered, grounded & remembered)
    for level, rows in enumerate(levels):
        rows, cols = np.flatnonzero(rows), np.flatnonzero(free)
        if not (rows.size and cols.size):
            continue
        # The candidates: of one group, within reach (found along north first).
        reach = config.reid_distance_m if level == 2 else config.max_distance_m
        i, j = near_pairs(x[rows, 0], points[cols, 0], reach)
        tr, mc = rows[i], cols[j]
        north, east = x[tr, 0] - points[mc, 0], x[tr, 1] - points[mc, 1]
        near = (north**2 + east**2 <= reach**2) & (track_groups[tr] == groups[mc])
        tr, mc = tr[near], mc[near]
        if level == 2:  # by the distance: the gate is reid_distance_m
            d2 = (north[near] ** 2 + east[near] ** 2) / reach**2 * config.gate_chi2
        else:
            d2 = mahalanobis2_pairs(x[tr, :2], p[tr, :2, :2], points[mc], sigmas[mc])
        r, c = gated_pairs(tr, mc, d2, config.gate_chi2, assign)
        matched[r] = c
        free[c] = False
    return matched


def _match_in_image(
    state: TrackerState,
    frame: _Observed,
    matched: IntArray,
    by_ground: BoolArray,
    track_groups: IntArray,
    config: TrackerConfig,
    assign: Assign,
) -> BoolArray:
    """What is left of both, by the overlap of each box with the box of a track seen in
    the previous frame (an older one is where the object was, and by now may be where the
    next car of its lane is): ``matched`` completed; the rows matched so."""
    n = len(state)
    found = frame.found
    taken = np.zeros(len(found), dtype=bool)
    taken[matched[by_ground]] = True
    cols = np.flatnonzero(frame.usable & frame.boxed & ~taken)
    rows = (
        np.flatnonzero(~by_ground & np.isfinite(state.boxes).all(axis=1) & _fresh(state))
        if n
        else np.zeros(0, np.int64)
    )
    by_image = np.zeros(n, dtype=bool)
    if rows.size and cols.size:
        overlap = iou_matrix(state.boxes[rows], found.boxes_xyxy[cols])
        allowed = track_groups[rows][:, None] == frame.groups[cols][None, :]
        r, c = gated_assignment(
            np.where(allowed, 1.0 - overlap, _FORBIDDEN), 1.0 - config.min_iou, assign
        )
        matched[rows[r]] = cols[c]
        by_image[rows[r]] = True
    return by_image


@dataclass(frozen=True, eq=False)
class _Filtered:
    """The filters after the frame's updates."""

    x: FloatArray
    p: FloatArray
    in_image: BoolArray
    georef_sigma_m: FloatArray


def _filtered(
    state: TrackerState,
    frame: _Observed,
    x: FloatArray,
    p: FloatArray,
    matched: IntArray,
    by_ground: BoolArray,
    by_image: BoolArray,
    config: TrackerConfig,
) -> _Filtered:
    """Ground updates at once; a georeferenced detection continuing a track by its box
    (the track was born of a box, or its ground estimate and the detection disagree past
    the gate while the boxes overlap: the overlap is the stronger evidence of identity)
    starts the ground state again at the detection, as does a remembered track's object
    seen again (its motion since is unknown)."""
    points, sigmas = frame.points, frame.sigmas
    x, p = x.copy(), p.copy()
    in_image = state.in_image.copy()
    revived = by_ground & state.remembered
    if (by_ground & ~revived).any():
        rows = np.flatnonzero(by_ground & ~revived)
        z = points[matched[rows]]
        x[rows], p[rows] = _update(x[rows], p[rows], z, sigmas[matched[rows]])
        in_image[rows] = False
    restart = by_image.copy()
    restart[by_image] = frame.on_ground[matched[by_image]]
    restart |= revived
    georef_sigma = state.georef_sigma_m.copy()
    grounded_now = by_ground | restart
    georef_sigma[grounded_now] = frame.found.sigma_m[matched[grounded_now]]
    if restart.any():
        rows = np.flatnonzero(restart)
        x[rows], p[rows] = _ground_start(points[matched[rows]], sigmas[matched[rows]], config)
        in_image[rows] = False
    in_image[by_image & ~restart] = True
    return _Filtered(x, p, in_image, georef_sigma)


@dataclass(frozen=True, eq=False)
class _History:
    """Each track's history after the frame, and which tracks end or are remembered."""

    #: The filters' states, a track remembered anew standing still (its speed 0).
    x: FloatArray
    hits: BoolArray
    age: IntArray
    last_seen_ns: IntArray
    frames_seen: IntArray
    best_score: FloatArray
    boxes: FloatArray
    votes: FloatArray
    met_rank: IntArray
    confirmed: BoolArray
    remember: BoolArray
    gone: BoolArray
    #: Track row → the older row whose object it is (it ends).
    merged_into: Dict[int, int]
    keep: BoolArray


def _histories(
    state: TrackerState,
    frame: _Observed,
    t_ns: int,
    x: FloatArray,
    matched: IntArray,
    seen: BoolArray,
    track_groups: IntArray,
    config: TrackerConfig,
) -> _History:
    """Hits, ages, sightings, scores, boxes and class votes; confirmations; the tracks that
    end (a tentative one whose window failed, one unseen too long), are remembered (a
    confirmed one that ends unseen while it stood still, where it stood: ``x``'s speed is
    zeroed in the state returned) or merge into an older one of their group."""
    n = len(state)
    found = frame.found
    window = config.confirm_window
    hits = _window(state.hits, window, n)
    hits = np.concatenate([hits[:, 1:], seen[:, None]], axis=1)
    age = np.minimum(state.age + 1, window)
    last_seen = np.where(seen, t_ns, state.last_seen_ns)
    frames_seen = state.frames_seen + seen
    best = state.best_score.copy()
    boxes = state.boxes.copy()
    votes = _widen(state.votes, n, len(frame.vocabulary), 0)
    met_rank = _widen(state.met_rank, n, len(frame.vocabulary), NOT_MET)
    rows = np.flatnonzero(seen)
    ks = matched[rows]
    best[rows] = np.maximum(best[rows], found.scores[ks])
    with_box = frame.boxed[ks]
    boxes[rows[with_box]] = found.boxes_xyxy[ks[with_box]]
    classes = frame.measured_class[ks]
    np.add.at(votes, (rows, classes), found.scores[ks])
    new_class = met_rank[rows, classes] == NOT_MET
    met_rank[rows[new_class], classes[new_class]] = frames_seen[rows[new_class]]
    confirmed = state.is_confirmed | (
        (hits.sum(axis=1) >= config.confirm_hits) & (best >= config.confirm_min_score)
    )
    failed = ~confirmed & (age >= window)
    # A confirmed track that ends unseen while it stood still is remembered where it stood.
    remembered = state.remembered
    unseen_ns = t_ns - last_seen
    ends = unseen_ns > config.end_after_ns
    still = np.hypot(x[:, 2], x[:, 3]) <= config.still_speed_mps
    remember = ((remembered & ~seen) | (ends & confirmed & still & np.isfinite(x).all(axis=1))) & (
        unseen_ns <= config.remember_s * 1e9
    )
    newly = remember & ~remembered
    if newly.any():
        x = x.copy()
        x[newly, 2:] = 0.0
    gone = failed | (ends & ~remember)
    merged_into = _merged(x, track_groups, gone | remember, config.merge_distance_m)
    gone[list(merged_into)] = True
    for row, into in merged_into.items():
        if seen[row] and not seen[into]:
            # The frame saw the object through the younger track: the older one was seen.
            last_seen[into], boxes[into] = t_ns, boxes[row]
            hits[into, -1], frames_seen[into] = True, frames_seen[into] + 1
    return _History(
        x=x,
        hits=hits,
        age=age,
        last_seen_ns=last_seen,
        frames_seen=frames_seen,
        best_score=best,
        boxes=boxes,
        votes=votes,
        met_rank=met_rank,
        confirmed=confirmed,
        remember=remember,
        gone=gone,
        merged_into=merged_into,
        keep=~gone,
    )


@dataclass(frozen=True, eq=False)
class _Births:
    """The tracks the frame starts: which measurements, and their first rows."""

    born: IntArray
    #: Measurement → the track row seen in this frame whose object it is a second box of.
    second: Dict[int, int]
    x: FloatArray
    p: FloatArray
    grounded: BoolArray
    hits: BoolArray
    votes: FloatArray
    met_rank: IntArray
    ids: IntArray


def _births(
    state: TrackerState,
    frame: _Observed,
    matched: IntArray,
    seen: BoolArray,
    keep: BoolArray,
    x: FloatArray,
    track_groups: IntArray,
    config: TrackerConfig,
) -> _Births:
    """A new track for every usable detection no track took (with a ground position or a
    box), but a box the frame's edge cuts, or a second box on an object a track saw in
    this frame."""
    found = frame.found
    count = len(found)
    on_ground = frame.on_ground
    used = np.zeros(count, dtype=bool)
    used[matched[seen]] = True
    # A box the frame's edge cuts starts no track: an object coming into view is born
    # whole a few frames later, not at a centre that moves as the edge uncovers it.
    whole = ~found.cut if found.cut is not None else np.ones(count, dtype=bool)
    starts = frame.usable & ~used & (on_ground | frame.boxed) & whole
    # Nor does one closer than merge_distance_m to a track of its group seen in this
    # frame: it is a second box on that track's object (which the rule above would end
    # a frame later — or not, once the two drifted apart).
    second = _second_boxes(
        frame.points, frame.groups, starts & on_ground, x, track_groups, seen & keep, config
    )
    starts[list(second)] = False
    born = np.flatnonzero(starts)
    b = born.size
    start_x, start_p = _ground_start(frame.points[born], frame.sigmas[born], config)
    grounded = on_ground[born]
    start_x[~grounded] = np.nan
    start_p[~grounded] = np.nan
    born_hits = np.zeros((b, config.confirm_window), dtype=bool)
    born_hits[:, -1] = True
    classes = len(frame.vocabulary)
    born_votes = np.zeros((b, classes))
    born_votes[np.arange(b), frame.measured_class[born]] = found.scores[born]
    born_rank = np.full((b, classes), NOT_MET, dtype=np.int64)
    born_rank[np.arange(b), frame.measured_class[born]] = 1
    new_ids = state.next_id + np.arange(b, dtype=np.int64)
    return _Births(
        born, second, start_x, start_p, grounded, born_hits, born_votes, born_rank, new_ids
    )


def _assigned(
    state: TrackerState,
    frame: _Observed,
    matched: IntArray,
    seen: BoolArray,
    merged_into: Dict[int, int],
    births: _Births,
) -> Tuple[Optional[int], ...]:
    """Per measurement, the identity of the track it continued or started (None: none)."""
    assigned_ids = np.full(len(frame.found), -1, dtype=np.int64)
    assigned_ids[matched[seen]] = state.ids[seen]
    for row, into in merged_into.items():
        assigned_ids[assigned_ids == state.ids[row]] = state.ids[into]
    assigned_ids[births.born] = births.ids
    for k, row in births.second.items():
        assigned_ids[k] = state.ids[row]
    for k, keeper in frame.duplicates.items():
        assigned_ids[k] = assigned_ids[keeper]
    return tuple(i if i >= 0 else None for i in assigned_ids.tolist())


def _next_state(
    state: TrackerState,
    frame: _Observed,
    t_ns: int,
    filtered: _Filtered,
    history: _History,
    births: _Births,
    assigned: Tuple[Optional[int], ...],
    config: TrackerConfig,
) -> TrackerState:
    """The tracks kept, then the tracks born, row by row."""
    found, born, keep = frame.found, births.born, history.keep
    b = born.size
    steady = b == 0 and bool(keep.all())  # most frames: no track ends, none is born

    def joined(kept: NDArray, new: NDArray) -> NDArray:  # type: ignore[type-arg]
        return kept if steady else np.concatenate([kept[keep], new])

    return TrackerState(
        origin_deg=frame.origin,
        next_id=state.next_id + b,
        t_ns=t_ns,
        ended=state.ended + int(history.gone.sum()),
        assigned=assigned,
        ids=joined(state.ids, births.ids),
        x=joined(history.x, births.x),
        p=joined(filtered.p, births.p),
        first_seen_ns=joined(state.first_seen_ns, np.full(b, t_ns, dtype=np.int64)),
        last_seen_ns=joined(history.last_seen_ns, np.full(b, t_ns, dtype=np.int64)),
        frames_seen=joined(history.frames_seen, np.ones(b, dtype=np.int64)),
        hits=joined(history.hits, births.hits),
        age=joined(history.age, np.ones(b, dtype=np.int64)),
        is_confirmed=joined(history.confirmed, np.full(b, config.confirm_hits == 1)),
        best_score=joined(history.best_score, found.scores[born]),
        in_image=joined(filtered.in_image, ~births.grounded),
        boxes=joined(history.boxes, found.boxes_xyxy[born]),
        vocabulary=frame.vocabulary,
        votes=joined(history.votes, births.votes),
        met_rank=joined(history.met_rank, births.met_rank),
        georef_sigma_m=joined(filtered.georef_sigma_m, found.sigma_m[born]),
        remembered=joined(history.remember, np.zeros(b, dtype=bool)),
    )


def _merged(x: FloatArray, groups: IntArray, gone: BoolArray, distance_m: float) -> Dict[int, int]:
    """Tracks that are an older track's object (row → the older row): of one group, and
    closer to it on the ground than ``distance_m``. Two tracks on one object take its
    detection in turn, frame by frame (a person and the shadow the detector also saw),
    and each turn is an identity switch; the older one stands."""
    rows = np.flatnonzero(~gone & np.isfinite(x).all(axis=1))
    older, younger = _close(x[rows, :2], groups[rows], x[rows, :2], groups[rows], distance_m)
    born_first = older < younger  # a lower row was born first
    return _lowest_per_key(rows[younger[born_first]], rows[older[born_first]])


def _second_boxes(
    points: FloatArray,
    groups: IntArray,
    candidates: BoolArray,
    x: FloatArray,
    track_groups: IntArray,
    rows: BoolArray,
    config: TrackerConfig,
) -> Dict[int, int]:
    """Candidate detections (measurement → track row) closer than ``merge_distance_m``
    on the ground to one of these track rows of their group (the oldest, where several
    are)."""
    cols, rows_at = np.flatnonzero(candidates), np.flatnonzero(rows)
    k, row = _close(
        points[cols], groups[cols], x[rows_at, :2], track_groups[rows_at], config.merge_distance_m
    )
    return _lowest_per_key(cols[k], rows_at[row])


def _close(
    a: FloatArray, a_groups: IntArray, b: FloatArray, b_groups: IntArray, distance_m: float
) -> Tuple[IntArray, IntArray]:
    """The pairs (i, j) of plane points ``a[i]`` and ``b[j]`` (north, east) of one group
    closer than ``distance_m``."""
    if not (len(a) and len(b) and distance_m > 0):
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    i, j = near_pairs(a[:, 0], b[:, 0], distance_m)
    north, east = a[i, 0] - b[j, 0], a[i, 1] - b[j, 1]
    close = (north**2 + east**2 < distance_m**2) & (a_groups[i] == b_groups[j])
    return i[close], j[close]


def _lowest_per_key(keys: IntArray, values: IntArray) -> Dict[int, int]:
    """Each key's lowest value (the oldest track row), in the keys' order."""
    keys, values = _lexsorted(keys, values)
    first = np.ones(keys.size, dtype=bool)
    first[1:] = keys[1:] != keys[:-1]
    return dict(zip(keys[first].tolist(), values[first].tolist()))


def _window(hits: BoolArray, window: int, rows: int) -> BoolArray:
    """The hit histories at ``window`` columns (the first frame's state has none)."""
    if hits.shape == (rows, window):
        return hits
    out = np.zeros((rows, window), dtype=bool)
    keep = min(window, hits.shape[1]) if hits.ndim == 2 else 0
    if keep and rows:
        out[:, window - keep :] = hits[:, hits.shape[1] - keep :]
    return out


def _widen(values: NDArray, rows: int, columns: int, fill: float) -> NDArray:  # type: ignore[type-arg]
    """Per-class values (votes, ranks) with a column for every class of the vocabulary,
    the new ones ``fill``."""
    out = np.full((rows, columns), fill, dtype=values.dtype)
    if values.size:
        out[:, : values.shape[1]] = values
    return out


def _ground_start(
    points: FloatArray, sigmas: FloatArray, config: TrackerConfig
) -> Tuple[FloatArray, FloatArray]:
    """(states, covariances) at measured ground positions, their speed unknown."""
    m = len(points)
    x = np.zeros((m, 4))
    x[:, :2] = points
    sigma = np.maximum(sigmas, config.min_sigma_m)
    p = np.zeros((m, 4, 4))
    p[:, 0, 0] = p[:, 1, 1] = sigma**2
    p[:, 2, 2] = p[:, 3, 3] = config.initial_speed_sigma_mps**2
    return x, p


def confirmed_ids(tracks: TrackerState) -> List[Optional[int]]:
    """Per detection of the last frame, the confirmed track it belongs to (None: none, or
    a track not yet confirmed)."""
    confirmed = set(tracks.ids[tracks.is_confirmed].tolist())
    return [i if i in confirmed else None for i in tracks.assigned]
