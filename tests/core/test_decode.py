"""What a model's outputs mean, on arrays alone (no onnxruntime here): the spec from what
the runtime says, the layouts, outputs told apart, thresholds by class, GSD tiles back on
the frame, the decoder whole."""

from __future__ import annotations

import re
import subprocess
import sys
from dataclasses import replace
from typing import Any, Dict, Sequence, Tuple

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from onboard.config import default_config
from onboard.core.boxes import Detections
from onboard.core.decode import (
    LOG_SIZE_LIMIT,
    Decoder,
    Dim,
    ModelSignature,
    decode_efficientdet,
    decode_onboard,
    decode_yolov5,
    decode_yolov8,
    decode_yolox,
    efficientdet_anchors,
    layout_class_count,
    model_policy,
    model_spec,
    nms_outputs,
    pair_outputs,
    score_filter,
    thresholds_problem,
    warm_up_inputs,
    yolox_grid,
)
from onboard.core.resize import plan_letterbox
from onboard.errors import DetectorError

DEFAULTS = default_config()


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


@pytest.mark.parametrize(
    ("layout", "shapes", "count"),
    [
        ("yolov8", [[1, 84, 8400]], 80),
        ("yolov8", [[1, 84, "anchors"]], 80),
        ("yolov5", [[1, 25200, 85]], 80),
        ("yolox", [[1, "n", 85]], 80),
        ("onboard", [[1, 8, "h", "w"], [1, 8, "h2", "w2"]], 4),
        ("efficientdet", [[1, 100, 4], [1, 100, 90]], 90),
        ("yolov8", [[1, "c", 8400]], None),
        ("detr", [[1, 300, 4], [1, 300, 80]], 80),
        ("nms", [[1, 1], [1, 100, 4], [1, 100], [1, 100]], None),
    ],
)
def test_the_class_count_is_read_from_the_outputs(layout: str, shapes: list, count: object) -> None:
    assert layout_class_count(layout, shapes) == (count, None)


@pytest.mark.parametrize(
    ("layout", "shapes"),
    [
        ("yolov8", [[1, 8, 92, 160]]),
        ("yolox", [[1, 8, 92, 160], [1, 8, 46, 80]]),
        ("efficientdet", [[1, 8, 92, 160]]),
        ("onboard", [[1, 84, 8400]]),
        ("yolov5", [[1, 100, 5]]),
        ("detr", [[1, 300, 4]]),
        ("nms", [[1, 100, 4]]),
    ],
)
def test_outputs_that_do_not_fit_the_layout_are_named(layout: str, shapes: list) -> None:
    count, problem = layout_class_count(layout, shapes)
    assert count is None
    assert problem is not None
    assert f"do not fit layout {layout}" in problem


# -- the spec from what the runtime says ---------------------------------------------------


def signature(
    metadata: Dict[str, str],
    outputs: Sequence[Tuple[str, Tuple[Dim, ...]]] = (("output", (1, 6, "n")),),
    input_shape: Tuple[Dim, ...] = (1, 3, "h", "w"),
) -> ModelSignature:
    return ModelSignature(
        "images",
        input_shape,
        tuple(name for name, _ in outputs),
        tuple(shape for _, shape in outputs),
        metadata,
    )


OURS = {
    "onboard.layout": "onboard",
    "onboard.classes": '["car", "person"]',
    "onboard.strides": "[8, 16]",
    "onboard.reference": '{"class": "car", "length_m": 4.5, "width_m": 1.8, "area_px2": 225}',
    "onboard.name": "bev-test",
}
OUR_OUTPUTS = (("p3", (1, 6, "h8", "w8")), ("p4", (1, 6, "h16", "w16")))


def test_our_metadata_says_what_the_model_is() -> None:
    spec = model_spec(signature(OURS, OUR_OUTPUTS), "models/bev.onnx", "bev")
    assert (spec.name, spec.layout, spec.classes) == ("bev-test", "onboard", ("car", "person"))
    assert spec.classes_from == "metadata onboard.classes"
    assert (spec.strides, spec.stride_px) == ((8, 16), 16)
    assert spec.fixed_input_wh is None  # h and w are symbolic
    assert not spec.dynamic_batch  # the batch is 1
    assert (spec.channels, spec.input_scale, spec.pad_value) == ("rgb", 1 / 255.0, 0.0)
    assert spec.padding == "bottom-right"
    assert spec.classes_warning is None
    policy = model_policy(DEFAULTS.adaptive, spec)
    assert policy.reference_area_px2 == 225.0  # the model's, not the configuration's 450
    assert policy.buckets_px == DEFAULTS.adaptive.buckets_px  # the deployment's, kept


def test_an_ultralytics_export_is_recognised_by_its_outputs_and_names() -> None:
    metadata = {"names": "{0: 'person', 1: 'car'}", "stride": "32", "task": "detect"}
    spec = model_spec(
        signature(metadata, (("output0", (1, 6, 8400)),), (1, 3, 640, 640)), "y.onnx", "y"
    )
    assert (spec.name, spec.layout, spec.classes) == ("y", "yolov8", ("person", "car"))
    assert (spec.fixed_input_wh, spec.dynamic_batch) == ((640, 640), False)
    assert (spec.pad_value, spec.stride_px) == (114.0, 32)
    # Sides rounded up to the model's stride, coarser than the configured one.
    assert model_policy(DEFAULTS.adaptive, spec).stride_px == 32
    assert warm_up_inputs(spec, [(320, 192)], max_batch=4) == [(1, 640, 640)]


def test_classes_from_a_labels_file_or_placeholders() -> None:
    plain = signature({"onboard.layout": "yolov8"})
    spec = model_spec(plain, "m.onnx", "m", labels=["a", "b"], labels_file="m.txt")
    assert (spec.classes, spec.classes_from) == (("a", "b"), "labels file m.txt")
    placeholders = model_spec(plain, "m.onnx", "m")
    assert placeholders.classes == ("class_0", "class_1")
    assert placeholders.classes_warning is not None
    assert "labels_file" in placeholders.classes_warning


@pytest.mark.parametrize(
    ("metadata", "outputs", "input_shape", "fragment"),
    [
        ({}, (("output", (1, 6, "n")),), (1, 3, "h", "w"), "not recognised from its outputs"),
        ({"onboard.layout": "yolo9000"}, (("o", (1, 6, 9)),), (1, 3, 8, 8), "yolo9000 unknown"),
        ({**OURS, "onboard.strides": "[8]"}, OUR_OUTPUTS, (1, 3, "h", "w"), "2 outputs but"),
        ({**OURS, "onboard.reference": "{car"}, OUR_OUTPUTS, (1, 3, "h", "w"), "is not JSON"),
        ({"names": "[not a dict", "onboard.layout": "yolov8"}, (("o", (1, 6, 9)),), (1, 3, 8, 8),
         "'names' is not a dict"),
        ({"onboard.layout": "yolov8", "onboard.classes": '["a"]'}, (("o", (1, 6, 9)),),
         (1, 3, 8, 8), "has 2 classes but metadata onboard.classes names 1"),
        ({"onboard.layout": "yolov8", "onboard.input": '{"pad": "middle"}'},
         (("o", (1, 6, 9)),), (1, 3, 8, 8), "onboard.input pad must be one of"),
        ({"onboard.layout": "yolov8"}, (("o", (1, 6, 9)),), (1, 8, 8), "is not NCHW"),
    ],
)  # fmt: skip
def test_a_model_that_cannot_be_understood_is_one_line_naming_it(
    metadata: Dict[str, str],
    outputs: Sequence[Tuple[str, Tuple[Dim, ...]]],
    input_shape: Tuple[Dim, ...],
    fragment: str,
) -> None:
    with pytest.raises(DetectorError, match=re.escape(fragment)) as raised:
        model_spec(signature(metadata, outputs, input_shape), "zoo/m.onnx", "m")
    assert str(raised.value).startswith("zoo/m.onnx: ")
    assert "\n" not in str(raised.value)


# -- outputs told apart ------------------------------------------------------------------


def test_boxes_and_scores_are_told_apart_by_name_then_by_shape() -> None:
    boxes, scores = np.zeros((1, 5, 4)), np.zeros((1, 5, 3))
    found = pair_outputs(("pred_logits", "pred_boxes"), (scores, boxes), "detr", "d.onnx")
    assert (found[0] is boxes, found[1] is scores) == (True, True)
    found = pair_outputs(("a", "b"), (scores, boxes), "detr", "d.onnx")
    assert (found[0] is boxes, found[1] is scores) == (True, True)
    with pytest.raises(DetectorError, match="boxes"):
        pair_outputs(("a",), (scores,), "efficientdet", "d.onnx")


def test_the_outputs_of_nms_in_the_graph_by_name_then_by_type() -> None:
    boxes = np.zeros((1, 3, 4), np.float32)
    scores = np.zeros((1, 3), np.float32)
    classes = np.zeros((1, 3), np.int64)
    count = np.array([2], np.int64)
    named = nms_outputs(("num_dets", "det_boxes", "det_scores", "det_classes"),
                        (count, boxes, scores, classes))  # fmt: skip
    assert [a is b for a, b in zip(named, (boxes, scores, classes, count))] == [True] * 4
    anonymous = nms_outputs(("a", "b", "c", "d"), (classes, count, scores, boxes))
    assert [a is b for a, b in zip(anonymous, (boxes, scores, classes, count))] == [True] * 4
    with pytest.raises(ValueError, match="no boxes"):
        nms_outputs(("a",), (scores,))


# -- thresholds by class, the class map --------------------------------------------------


def test_each_class_has_its_threshold_by_its_name_or_its_mapped_name() -> None:
    config = replace(
        DEFAULTS.detector,
        score_threshold=0.3,
        class_score_thresholds=(("person", 0.6), ("truck", 0.5)),
        class_map=(("car", "car"), ("bus", "truck"), ("person", "person")),
        unmapped="drop",
    )
    spec = model_spec(signature({"onboard.layout": "yolov8"}, (("o", (1, 8, 9)),)), "m.onnx", "m",
                      labels=["car", "bus", "person", "kite"])  # fmt: skip
    decoder = Decoder(spec, config)
    assert decoder.thresholds == [0.3, 0.5, 0.6, 0.3]
    assert decoder.service_classes == ("car", "truck", "person", "kite")
    assert decoder.mapped == ("car", "truck", "person", None)
    assert (decoder.class_name(1), decoder.mapped_name(1), decoder.mapped_name(9)) == (
        "bus",
        "truck",
        "9",
    )
    assert thresholds_problem(config, [decoder]) is None
    typo = replace(config, class_score_thresholds=(("persn", 0.5),))
    assert "did you mean 'person'" in str(thresholds_problem(typo, [decoder]))
    with pytest.raises(DetectorError, match="class_map names 'buss'"):
        Decoder(spec, replace(config, class_map=(("buss", "truck"),)))


# -- the decoder whole: a frame, and GSD tiles ---------------------------------------------


def yolov8_rows(boxes_cxcywh: Sequence[Sequence[float]], scores: Sequence[Sequence[float]]) -> Any:
    rows = [list(b) + list(s) for b, s in zip(boxes_cxcywh, scores)]
    return np.array(rows, dtype=np.float64).T[None]  # [1, 4 + nc, N]


def test_a_letterboxed_frame_decodes_to_native_pixels_with_nms_per_class() -> None:
    model = signature({"onboard.layout": "yolov8"}, (("o", (1, 6, "n")),), (1, 3, 640, 640))
    spec = model_spec(model, "m.onnx", "m", labels=["car", "person"])
    decoder = Decoder(spec, DEFAULTS.detector)
    plan = plan_letterbox((1280, 720), (640, 640))  # × 0.5, padded below
    output = yolov8_rows(
        [[100, 50, 30, 12], [102, 51, 30, 12], [100, 50, 30, 12], [300, 500, 4, 4], [9, 9, 2, 2]],
        [[0.9, 0.0], [0.8, 0.0], [0.0, 0.7], [0.0, 0.9], [0.1, 0.0]],
    )
    found = decoder.decode([output], plan)
    # The second car is suppressed by the first, not the person on it; the weak car is
    # below the threshold; the person at y 500 lies wholly in the padding (below 360).
    assert [decoder.class_name(int(c)) for c in found.classes] == ["car", "person"]
    np.testing.assert_allclose(found.boxes_xyxy[0], [170, 88, 230, 112])
    with pytest.raises(DetectorError, match="do not fit layout yolov8"):
        decoder.decode([np.zeros((1, 6))], plan)
    with pytest.raises(DetectorError, match="more classes than the 2 names"):
        decoder.decode([yolov8_rows([[9, 9, 9, 9]], [[0.0, 0.0, 0.9]])], plan)


def test_gsd_tiles_come_back_to_the_frame_and_a_box_a_tile_edge_cuts_is_dropped() -> None:
    model = signature({"onboard.layout": "yolov8"}, (("o", (2, 5, "n")),), ("b", 3, 100, 120))
    spec = model_spec(model, "m.onnx", "m", labels=["car"])
    assert spec.dynamic_batch
    decoder = Decoder(spec, DEFAULTS.detector)
    # A 200 × 100 frame at scale 1 in two 120 × 100 tiles, at x 0 and 80 (40 px overlap).
    plan = replace(
        plan_letterbox((200, 100), (120, 100)),
        scale=1.0,
        resized_wh=(200, 100),
        tiles=((0, 0), (80, 0)),
    )
    left = [[25, 50, 30, 10], [110, 50, 20, 10], [100, 50, 30, 10]]  # in tile 0's pixels
    right = [[35, 50, 30, 10], [20, 50, 30, 10]]  # in tile 1's: x 100-130 and 85-115
    output = np.concatenate(
        [
            yolov8_rows(left, [[0.9], [0.95], [0.7]]),
            yolov8_rows([*right, [0, 0, 0, 0]], [[0.85], [0.75], [0.0]]),
        ]
    )
    found = decoder.decode([output], plan)
    # Tile 0's box at x 100-120 touches its right edge inside the frame: dropped, though it
    # scores best (NMS would have kept it); the whole car (x 100-130) is tile 1's. The car
    # at x 85-115 that both tiles saw whole is one box.
    spans = sorted((x1, x2) for x1, _, x2, _ in found.boxes_xyxy.tolist())
    assert spans == [(10.0, 40.0), (85.0, 115.0), (100.0, 130.0)]


def test_decoding_needs_no_onnxruntime() -> None:
    code = (
        "import sys; sys.modules['onnxruntime'] = None\n"
        "import onboard.core.decode\n"
        "assert 'onnxruntime' not in [m for m in sys.modules if sys.modules[m] is not None]\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=False)
    assert done.returncode == 0, done.stderr


def test_a_packed_row_of_buses_and_cars_is_one_box_per_vehicle() -> None:
    """Real nadir frames gave two or three boxes a bus (a car box on its front, a truck box
    on its rear, shifted) and a straddling box between parked cars: across the vehicle
    classes, and within one another, they are one vehicle, its best box kept."""
    model = signature({"onboard.layout": "yolov8"}, (("o", (1, 8, "n")),), (1, 3, 640, 640))
    spec = model_spec(model, "m.onnx", "m", labels=["car", "van", "truck", "person"])
    plan = plan_letterbox((640, 640), (640, 640))
    boxes, scores = [], []
    for k in range(4):  # four 12 m buses nose to tail-gap, 60 × 14 px, in a row
        x = 40.0 + 70.0 * k
        boxes += [[x + 30, 100, 60, 14], [x + 14, 100, 28, 14], [x + 38, 101, 44, 13]]
        scores += [[0.0, 0.0, 0.8, 0.0], [0.6, 0.0, 0.0, 0.0], [0.0, 0.0, 0.5, 0.0]]
    for k in range(5):  # five parked cars side by side, 10 × 22 px, 1 px apart
        boxes.append([60.0 + 11.0 * k, 200, 10, 22])
        scores.append([0.7, 0.0, 0.0, 0.0])
    # A person standing at a bus's door is not a vehicle: never suppressed by one.
    boxes.append([70.0, 104, 4, 4])
    scores.append([0.0, 0.0, 0.0, 0.6])
    output = yolov8_rows(boxes, scores)
    found = Decoder(spec, DEFAULTS.detector).decode([output], plan)
    names = [spec.classes[int(c)] for c in found.classes]
    assert names.count("truck") == 4  # one box a bus, the whole bus's
    assert names.count("car") == 5  # every parked car, none merged with its neighbour
    assert names.count("person") == 1
    buses = found.boxes_xyxy[[n == "truck" for n in names]]
    np.testing.assert_allclose(np.sort(buses[:, 2] - buses[:, 0]), [60.0] * 4)
    # Within each class only (the settings off), today's duplicates come back.
    per_class = replace(DEFAULTS.detector, merge_classes=(), containment_threshold=1.0)
    doubled = Decoder(spec, per_class).decode([output], plan)
    assert len(doubled) > len(found)
    assert [spec.classes[int(c)] for c in doubled.classes].count("car") == 9
