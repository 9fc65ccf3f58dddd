"""Decoding of the common ONNX layouts, score filters and per-class NMS."""

from __future__ import annotations

from typing import Tuple

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from onboard.core.boxes import (
    Detections,
    batched_nms,
    decode_yolov5,
    decode_yolov8,
    decode_yolox,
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
