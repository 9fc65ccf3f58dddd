"""Boxes: detections as arrays, overlaps, per-class NMS, the one matcher.

Pure numpy, shared by the decoder (:mod:`onboard.core.decode`), training evaluation,
the tracker and the scores against the truth. Boxes are (x1, y1, x2, y2) in pixels.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import List, Optional, Sequence, Tuple

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]


@dataclass(frozen=True)
class Detections:
    """Boxes (N × 4, x1 y1 x2 y2), their scores (N) and class indices (N)."""

    boxes_xyxy: FloatArray
    scores: FloatArray
    classes: IntArray

    def __len__(self) -> int:
        return len(self.scores)

    def take(self, index: NDArray[np.int64]) -> Detections:
        return Detections(self.boxes_xyxy[index], self.scores[index], self.classes[index])


def concatenate(parts: Sequence[Detections]) -> Detections:
    """One set of detections from several (the tiles of a frame)."""
    if len(parts) == 1:
        return parts[0]
    return Detections(
        np.concatenate([p.boxes_xyxy for p in parts]).reshape(-1, 4),
        np.concatenate([p.scores for p in parts]),
        np.concatenate([p.classes for p in parts]).astype(np.int64),
    )


def cxcywh_to_xyxy(boxes: FloatArray) -> FloatArray:
    cx, cy, w, h = boxes[:, 0], boxes[:, 1], boxes[:, 2], boxes[:, 3]
    return np.stack([cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2], axis=1)


def iou_matrix(a: FloatArray, b: FloatArray, of_smaller: bool = False) -> FloatArray:
    """Intersection over union of every box of ``a`` with every box of ``b``; with
    ``of_smaller``, over the smaller box's area instead (1 for a box inside another)."""
    return iou_pairs(a[:, None, :], b[None, :, :], of_smaller)


def iou_pairs(a: FloatArray, b: FloatArray, of_smaller: bool = False) -> FloatArray:
    """:func:`iou_matrix` of boxes taken in pairs (``a`` and ``b``: boxes on the last
    axis, the others broadcast against each other)."""
    # np.maximum(x, 0), not np.clip: the same values at a tenth of the call's cost
    # (NMS calls this once a kept box on large inputs).
    area_a = np.maximum(a[..., 2] - a[..., 0], 0.0) * np.maximum(a[..., 3] - a[..., 1], 0.0)
    area_b = np.maximum(b[..., 2] - b[..., 0], 0.0) * np.maximum(b[..., 3] - b[..., 1], 0.0)
    x1 = np.maximum(a[..., 0], b[..., 0])
    y1 = np.maximum(a[..., 1], b[..., 1])
    x2 = np.minimum(a[..., 2], b[..., 2])
    y2 = np.minimum(a[..., 3], b[..., 3])
    inter = np.maximum(x2 - x1, 0.0) * np.maximum(y2 - y1, 0.0)
    union = np.minimum(area_a, area_b) if of_smaller else area_a + area_b - inter
    result: FloatArray = np.where(union > 0, inter / np.where(union > 0, union, 1.0), 0.0)
    return result


def match_boxes(
    boxes_a: FloatArray,
    scores_a: FloatArray,
    classes_a: Sequence[str],
    boxes_b: FloatArray,
    classes_b: Sequence[str],
    min_iou: float = 0.5,
) -> List[Tuple[int, int]]:
    """(index in a, index in b) pairs: greedy, the best-scoring box of ``a`` first, each to
    the unmatched box of ``b`` of the same class it overlaps most, at IoU ≥ ``min_iou``.

    The one matcher: detections against the truth (``onboard bench``, ``onboard sim``)
    and one run against another (``onboard replay --compare``).
    """
    pairs: List[Tuple[int, int]] = []
    if not len(boxes_a) or not len(boxes_b):
        return pairs
    overlaps = iou_matrix(boxes_a, boxes_b)
    same = np.array([[a == b for b in classes_b] for a in classes_a], dtype=bool)
    free = np.ones(len(boxes_b), dtype=bool)
    for index in np.argsort(-np.asarray(scores_a), kind="stable"):
        candidates = np.where(same[index] & free, overlaps[index], 0.0)
        best = int(np.argmax(candidates))
        if candidates[best] >= min_iou:
            free[best] = False
            pairs.append((int(index), best))
    return pairs


#: Up to this many boxes NMS computes the whole IoU matrix (measured twice as fast as a
#: row a kept box at 1,000 boxes, slower at 4,000); beyond, one row a kept box.
NMS_MATRIX_MAX_BOXES = 1024
#: The matrix is computed in blocks of rows, each of the IoU's float64 temporaries at most
#: this large: N × N at once made a dozen of 8 MB alive together (a 64 MB peak at 1,000
#: boxes, a frame's worth of candidates). Half the service's mmap threshold (256 KiB,
#: onboard.adapters.allocator), so that they come from the heap and are reused, not
#: mapped and faulted in anew: at 1,000 boxes 12 ms instead of 40 (whole) or 80 (blocks
#: of 0.5 MB), with a 2 MB peak.
NMS_BLOCK_BYTES = 128 * 1024


def nms(
    boxes_xyxy: FloatArray,
    scores: FloatArray,
    iou_threshold: float,
    containment_threshold: float = 1.0,
) -> IntArray:
    """Greedy non-maximum suppression: indices kept, highest score first.

    A box is suppressed when its IoU with a kept, higher-scoring box exceeds
    ``iou_threshold``, or when more than ``containment_threshold`` of the smaller of
    the two lies inside the other (below 1: a part-length box on a bus, whose IoU
    with the whole is small). Ties in score keep the lower index (stable order).
    """
    contained = containment_threshold < 1.0
    order = np.argsort(-scores, kind="stable")
    if order.size <= NMS_MATRIX_MAX_BOXES:
        # Every pair's overlap at once, then the greedy pass over rows of booleans:
        # one IoU computation instead of one a kept box.
        ordered = boxes_xyxy[order]
        suppresses = np.empty((order.size, order.size), dtype=bool)
        step = max(1, NMS_BLOCK_BYTES // (8 * order.size))
        for start in range(0, order.size, step):
            rows = slice(start, start + step)
            np.greater(iou_matrix(ordered[rows], ordered), iou_threshold, out=suppresses[rows])
            if contained:
                inside = iou_matrix(ordered[rows], ordered, of_smaller=True)
                suppresses[rows] |= inside > containment_threshold
        suppressed = np.zeros(order.size, dtype=bool)
        kept = []
        for index in range(order.size):
            if not suppressed[index]:
                kept.append(index)
                suppressed |= suppresses[index]
        return np.asarray(order[kept], dtype=np.int64)
    keep = []
    while order.size:
        best = order[0]
        keep.append(best)
        if order.size == 1:
            break
        overlaps = iou_matrix(boxes_xyxy[best : best + 1], boxes_xyxy[order[1:]])[0]
        apart = overlaps <= iou_threshold
        if contained:
            inside = iou_matrix(boxes_xyxy[best : best + 1], boxes_xyxy[order[1:]], True)[0]
            apart &= inside <= containment_threshold
        order = order[1:][apart]
    return np.array(keep, dtype=np.int64)


def batched_nms(
    detections: Detections,
    iou_threshold: float,
    groups: Optional[IntArray] = None,
    containment_threshold: float = 1.0,
) -> Detections:
    """NMS within each group of classes (``groups[class]``: its group; None: each class its
    own): a car never suppresses a person, and where car, van and truck are one group, a
    truck box on a car's place is one object, the best-scoring class kept.
    ``containment_threshold`` as :func:`nms`'s."""
    if not len(detections):
        return detections
    group_of = detections.classes if groups is None else groups[detections.classes]
    kept = [
        np.flatnonzero(group_of == g)[
            nms(
                detections.boxes_xyxy[group_of == g],
                detections.scores[group_of == g],
                iou_threshold,
                containment_threshold,
            )
        ]
        for g in np.unique(group_of)
    ]
    index = np.concatenate(kept)
    index = index[np.argsort(-detections.scores[index], kind="stable")]
    return detections.take(index)
