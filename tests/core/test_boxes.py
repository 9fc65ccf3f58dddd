"""Decoding of the common ONNX layouts, score filters and per-class NMS."""

from __future__ import annotations

import tracemalloc
from typing import Tuple

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from onboard.core import boxes as boxes_module
from onboard.core.boxes import (
    LOG_SIZE_LIMIT,
    Detections,
    batched_nms,
    decode_efficientdet,
    decode_onboard,
    decode_yolov5,
    decode_yolov8,
    decode_yolox,
    efficientdet_anchors,
    iou_matrix,
    nms,
    score_filter,
    yolox_grid,
)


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


def test_per_class_thresholds() -> None:
    detections = Detections(np.zeros((3, 4)), np.array([0.3, 0.3, 0.6]), np.array([0, 1, 1]))
    assert len(score_filter(detections, 0.5)) == 1
    assert score_filter(detections, 0.5, per_class=[0.2, 0.5]).scores.tolist() == [0.3, 0.6]


def test_yolov8_layout() -> None:
    # Two candidates, three classes: [1, 4 + 3, 2].
    output = np.zeros((1, 7, 2))
    output[0, :4, 0] = [50, 40, 20, 10]
    output[0, 4:, 0] = [0.1, 0.8, 0.05]
    output[0, :4, 1] = [10, 10, 4, 4]
    output[0, 4:, 1] = [0.6, 0.2, 0.1]
    decoded = decode_yolov8(output)
    assert decoded.boxes_xyxy[0].tolist() == [40, 35, 60, 45]
    assert decoded.classes.tolist() == [1, 0]
    assert decoded.scores.tolist() == pytest.approx([0.8, 0.6])


def test_yolov5_layout_multiplies_objectness() -> None:
    output = np.array([[[50, 40, 20, 10, 0.5, 0.1, 0.9]]])
    decoded = decode_yolov5(output)
    assert decoded.scores.tolist() == pytest.approx([0.45])
    assert decoded.classes.tolist() == [1]


def test_yolox_grid_decoding() -> None:
    input_hw = (64, 96)
    cells, strides = yolox_grid(input_hw)
    assert set(strides.tolist()) == {8.0, 16.0, 32.0}
    assert len(cells) == 8 * 12 + 4 * 6 + 2 * 3
    output = np.zeros((1, len(cells), 6))
    # The candidate of stride 16 at grid (x 2, y 1): offset 0.5, size log(2).
    index = 8 * 12 + 1 * 6 + 2
    output[0, index] = [0.5, 0.5, np.log(2), np.log(3), 0.9, 0.8]
    decoded = decode_yolox(output, input_hw)
    best = int(np.argmax(decoded.scores))
    assert best == index
    assert decoded.boxes_xyxy[best].tolist() == pytest.approx([40 - 16, 24 - 24, 40 + 16, 24 + 24])
    with pytest.raises(ValueError, match="YOLOX output has 3 candidates"):
        decode_yolox(np.zeros((1, 3, 6)), input_hw)


def _onboard_map(rows: int, cols: int, classes: int) -> np.ndarray:
    level = np.zeros((1, 4 + classes, rows, cols))
    level[0, 4:] = -20.0  # every cell background
    return level


@given(
    st.integers(0, 9),
    st.integers(0, 7),
    st.floats(-0.5, 0.5),
    st.floats(-0.5, 0.5),
    st.floats(0.5, 60.0),
    st.floats(0.5, 60.0),
    st.sampled_from([8, 16, 32]),
)
def test_onboard_layout_decodes_one_cell_to_its_box(
    col: int, row: int, dx: float, dy: float, width: float, height: float, stride: int
) -> None:
    level = _onboard_map(8, 10, 3)
    level[0, :4, row, col] = [dx, dy, np.log(width / stride), np.log(height / stride)]
    level[0, 4 + 2, row, col] = 3.0
    found = decode_onboard([level], [stride], 0.5)
    cx, cy = (col + 0.5 + dx) * stride, (row + 0.5 + dy) * stride
    assert len(found) == 1
    np.testing.assert_allclose(
        found.boxes_xyxy[0],
        [cx - width / 2, cy - height / 2, cx + width / 2, cy + height / 2],
        rtol=1e-9,
        atol=1e-9,
    )
    assert found.classes[0] == 2
    assert found.scores[0] == pytest.approx(1 / (1 + np.exp(-3.0)))


def test_onboard_layout_thresholds_and_levels() -> None:
    fine, coarse = _onboard_map(4, 4, 2), _onboard_map(2, 2, 2)
    fine[0, 4, 0, 0] = 0.0  # score 0.5
    fine[0, 5, 3, 3] = -1.0  # score 0.27
    coarse[0, 5, 1, 0] = 2.0  # score 0.88
    found = decode_onboard([fine, coarse], [8, 16], 0.4)
    assert sorted(found.scores.round(2).tolist()) == [0.5, 0.88]
    assert sorted(found.classes.tolist()) == [0, 1]
    # The coarse cell (row 1, col 0) at stride 16 has its centre at (8, 24).
    centre = found.boxes_xyxy[found.classes == 1][0]
    assert ((centre[0] + centre[2]) / 2, (centre[1] + centre[3]) / 2) == (8.0, 24.0)
    assert len(decode_onboard([fine, coarse], [8, 16], 0.0)) == 16 + 4


def test_onboard_layout_clamps_sizes_and_checks_shapes() -> None:
    level = _onboard_map(1, 1, 1)
    level[0, 2:4, 0, 0] = 80.0  # exp(80) would overflow any box
    level[0, 4, 0, 0] = 5.0
    box = decode_onboard([level], [8], 0.5).boxes_xyxy[0]
    assert box[2] - box[0] == pytest.approx(np.exp(LOG_SIZE_LIMIT) * 8)
    with pytest.raises(ValueError, match="2 strides"):
        decode_onboard([level], [8, 16])
    with pytest.raises(ValueError, match=r"\[1, 4 \+ nc, H, W\]"):
        decode_onboard([np.zeros((1, 4, 2, 2))], [8])


def test_efficientdet_anchors_match_the_published_count_and_order() -> None:
    anchors = efficientdet_anchors((512, 512))
    assert anchors.shape == (49104, 4)  # EfficientDet-D0 at 512 × 512
    # The first cell's nine anchors are centred on (4, 4); the first is square, 32 px.
    np.testing.assert_allclose(anchors[0], [-12.0, -12.0, 20.0, 20.0])
    np.testing.assert_allclose((anchors[:9, :2] + anchors[:9, 2:]) / 2, np.full((9, 2), 4.0))
    np.testing.assert_allclose((anchors[9, :2] + anchors[9, 2:]) / 2, [12.0, 4.0])


def test_efficientdet_decoding_moves_and_scales_anchors() -> None:
    anchors = efficientdet_anchors((128, 128))
    deltas = np.zeros((1, len(anchors), 4))
    scores = np.zeros((1, len(anchors), 2))
    scores[0, 5, 1] = 0.9
    deltas[0, 5] = [0.25, -0.5, np.log(2.0), 0.0]  # dy, dx, dh, dw
    found = score_filter(decode_efficientdet(deltas, scores, (128, 128)), 0.5)
    x1, y1, x2, y2 = anchors[5]
    width, height = x2 - x1, y2 - y1
    cx, cy = (x1 + x2) / 2 - 0.5 * width, (y1 + y2) / 2 + 0.25 * height
    np.testing.assert_allclose(
        found.boxes_xyxy[0], [cx - width / 2, cy - height, cx + width / 2, cy + height]
    )
    assert found.classes.tolist() == [1]
    with pytest.raises(ValueError, match="anchors"):
        decode_efficientdet(deltas, scores, (256, 128))
