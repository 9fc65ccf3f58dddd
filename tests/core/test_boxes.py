"""Boxes: NMS (whole, in blocks, row by row, per class)."""

from __future__ import annotations

import tracemalloc
from typing import Tuple

import numpy as np
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from onboard.core import boxes as boxes_module
from onboard.core.boxes import Detections, batched_nms, iou_matrix, nms


@st.composite
def box_sets(draw: st.DrawFn) -> Tuple[np.ndarray, np.ndarray]:
    count = draw(st.integers(1, 40))
    corners = draw(hnp.arrays(np.float64, (count, 2), elements=st.floats(0, 200)))
    sizes = draw(hnp.arrays(np.float64, (count, 2), elements=st.floats(1, 60)))
    scores = draw(hnp.arrays(np.float64, count, elements=st.floats(0, 1), unique=True))
    return np.concatenate([corners, corners + sizes], axis=1), scores


@given(box_sets(), st.floats(0.1, 0.9))
def test_nms_keeps_no_overlapping_pair_and_suppresses_only_under_a_winner(
    data: Tuple[np.ndarray, np.ndarray], threshold: float
) -> None:
    boxes, scores = data
    keep = nms(boxes, scores, threshold)
    kept = boxes[keep]
    overlaps = iou_matrix(kept, kept)
    np.fill_diagonal(overlaps, 0.0)
    assert (overlaps <= threshold + 1e-12).all()
    assert list(scores[keep]) == sorted(scores[keep], reverse=True)
    for dropped in set(range(len(boxes))) - set(keep.tolist()):
        winners = keep[scores[keep] > scores[dropped]]
        assert (iou_matrix(boxes[dropped : dropped + 1], boxes[winners]) > threshold).any()


@given(box_sets(), st.floats(0.1, 0.9))
def test_nms_over_the_whole_matrix_keeps_what_row_by_row_keeps(
    data: Tuple[np.ndarray, np.ndarray], threshold: float
) -> None:
    boxes, scores = data
    whole = nms(boxes, scores, threshold)  # 40 boxes at most: the matrix, in one block
    saved = boxes_module.NMS_MATRIX_MAX_BOXES, boxes_module.NMS_BLOCK_BYTES
    try:
        boxes_module.NMS_BLOCK_BYTES = 1  # the matrix a row at a time
        in_blocks = nms(boxes, scores, threshold)
        boxes_module.NMS_MATRIX_MAX_BOXES = 0  # every set is over the limit: a row a kept box
        by_rows = nms(boxes, scores, threshold)
    finally:
        boxes_module.NMS_MATRIX_MAX_BOXES, boxes_module.NMS_BLOCK_BYTES = saved
    assert whole.tolist() == in_blocks.tolist() == by_rows.tolist()


def test_nms_of_a_frames_candidates_holds_little_more_than_its_matrix_of_booleans() -> None:
    # 1,000 candidates around 140 objects: the whole float64 IoU matrix at once held a
    # dozen temporaries of 8 MB together (64 MB); in blocks, the N x N booleans and a
    # block's temporaries.
    rng = np.random.default_rng(1)
    objects = np.repeat(rng.uniform(0, 1200, (140, 2)), 7, axis=0)
    corners = objects + rng.normal(0, 2, objects.shape)
    sizes = np.repeat(rng.uniform(10, 40, (140, 2)), 7, axis=0) + rng.normal(0, 2, objects.shape)
    boxes, scores = np.concatenate([corners, corners + sizes], axis=1), rng.uniform(0, 1, 980)
    tracemalloc.start()
    try:
        kept = nms(boxes, scores, 0.5)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert 100 < len(kept) < 300, len(kept)
    assert peak < 980 * 980 + 4_000_000, peak


def test_nms_per_class() -> None:
    boxes = np.array([[0, 0, 10, 10], [1, 1, 11, 11], [0, 0, 10, 10]], dtype=np.float64)
    detections = Detections(boxes, np.array([0.9, 0.8, 0.7]), np.array([0, 0, 1]))
    kept = batched_nms(detections, 0.5)
    assert sorted(kept.classes.tolist()) == [0, 1]  # the person survives the car
    assert kept.scores.tolist() == [0.9, 0.7]
