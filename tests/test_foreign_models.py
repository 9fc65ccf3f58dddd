"""Models people already have: any class count, names from where the model or the
configuration gives them, the class map to the service's classes, and a one-line error for
every combination that does not fit — run as a user runs `onboard detect`."""

from __future__ import annotations

import json
from pathlib import Path
from typing import List, Optional

import cv2
import numpy as np
import pytest

from onboard.core.classes import COCO_CLASSES
from onboard.models import MODELS_DIR
from tests.adapters.onnx_models import constant_detector, yolov8_candidates
from tests.helpers import assert_one_line_error, run_onboard

COCO = len(COCO_CLASSES)


def one_hot(count: int, index: int, score: float) -> List[float]:
    scores = [0.0] * count
    scores[index] = score
    return scores


@pytest.fixture
def image(tmp_path: Path) -> Path:
    path = tmp_path / "frame.png"
    cv2.imwrite(str(path), np.full((720, 1280, 3), 100, np.uint8))
    return path


@pytest.fixture
def yolox_nano(tmp_path: Path) -> Path:
    """A COCO YOLOX-nano as people export it: 80 classes, fixed 416 × 416, raw grid output,
    no class metadata. One candidate: a bus (class 5) in the first stride-8 cell."""
    cells = (416 // 8) ** 2 + (416 // 16) ** 2 + (416 // 32) ** 2
    rows = np.zeros((1, cells, 5 + COCO))
    # Centre (2 + 0) × 8 = 16 px, size e^log(4) × 8 = 32 by 16 px.
    rows[0, 0, :5] = [2.0, 2.0, np.log(4.0), np.log(2.0), 0.95]
    rows[0, 0, 5 + COCO_CLASSES.index("bus")] = 0.9
    return constant_detector(tmp_path / "yolox_nano.onnx", rows, input_hw=(416, 416))


@pytest.fixture
def ultralytics_coco(tmp_path: Path) -> Path:
    """An Ultralytics-style export: `names` metadata, 1 × (4 + 80) × N, fixed 640 × 640."""
    candidates = yolov8_candidates(
        [[100, 100, 40, 20], [300, 300, 30, 30], [500, 200, 10, 30]],
        [one_hot(COCO, 5, 0.9), one_hot(COCO, 16, 0.8), one_hot(COCO, 0, 0.7)],
    )  # a bus, a dog, a person
    names = repr(dict(enumerate(COCO_CLASSES)))
    return constant_detector(
        tmp_path / "yolov8n.onnx", candidates, input_hw=(640, 640), metadata={"names": names}
    )


def detect(model: Path, image: Path, *more: str, config: str = "") -> List[dict]:
    args = ["detect", str(image), "--expert", "baseline", "--model", str(model), "--json"]
    done = run_onboard(*args, *(["--config", config] if config else []), *more)
    assert done.returncode == 0, done.stderr
    records: List[dict] = json.loads(done.stdout)
    return records


def write_config(folder: Path, text: str) -> str:
    path = folder / "onboard.toml"
    path.write_text(text)
    return str(path)


def test_a_coco_yolox_without_names_runs_with_placeholders_and_says_so(
    yolox_nano: Path, image: Path
) -> None:
    done = run_onboard(
        "detect",
        str(image),
        "--expert",
        "baseline",
        "--model",
        str(yolox_nano),
        "--layout",
        "yolox",
        "--json",
    )
    assert done.returncode == 0, done.stderr
    assert "Traceback" not in done.stderr
    assert "names none of its 80 classes" in done.stderr
    (record,) = json.loads(done.stdout)
    assert record["model_class"] == record["class"] == "class_5"
    # Letterboxed 1280 → 416: the box [0, 8, 32, 24] scales back by 1280 / 416.
    np.testing.assert_allclose(record["box_xyxy"], np.array([0, 8, 32, 24]) * 1280 / 416)


def test_a_labels_file_names_the_classes_and_the_coco_map_applies(
    yolox_nano: Path, image: Path, tmp_path: Path
) -> None:
    labels = tmp_path / "coco.txt"
    labels.write_text("# COCO, in class order\n" + "\n".join(COCO_CLASSES) + "\n")
    config = write_config(tmp_path, f'[detector]\nlabels_file = "{labels}"\n')
    (record,) = detect(yolox_nano, image, "--layout", "yolox", config=config)
    assert (record["model_class"], record["class"]) == ("bus", "truck")


def test_ultralytics_names_are_read_and_the_map_keeps_or_drops(
    ultralytics_coco: Path, image: Path, tmp_path: Path
) -> None:
    records = detect(ultralytics_coco, image, "--layout", "yolov8")
    assert [(r["model_class"], r["class"]) for r in records] == [
        ("bus", "truck"),
        ("dog", "dog"),
        ("person", "person"),
    ]
    config = write_config(
        tmp_path,
        '[detector]\nclass_map = { bus = "truck", person = "person" }\nunmapped = "drop"\n',
    )
    kept = detect(ultralytics_coco, image, "--layout", "yolov8", config=config)
    assert [r["class"] for r in kept] == ["truck", "person"]


def test_thresholds_are_keyed_by_either_name(
    ultralytics_coco: Path, image: Path, tmp_path: Path
) -> None:
    config = write_config(
        tmp_path, "[detector]\nclass_score_thresholds = { truck = 0.95, dog = 0.85 }\n"
    )
    records = detect(ultralytics_coco, image, "--layout", "yolov8", config=config)
    assert [r["model_class"] for r in records] == ["person"]


@pytest.mark.parametrize(
    ("toml", "layout", "fragments"),
    [
        ("", "yolov8", ["baseline.onnx: outputs", "do not fit layout yolov8"]),
        ("", "yolox", ["baseline.onnx: outputs", "do not fit layout yolox"]),
        ("", "efficientdet", ["baseline.onnx: outputs", "do not fit layout efficientdet"]),
    ],
)
def test_a_wrong_layout_on_the_bundled_baseline_is_one_line(
    image: Path, tmp_path: Path, toml: str, layout: str, fragments: List[str]
) -> None:
    done = run_onboard(
        "detect",
        str(image),
        "--expert",
        "baseline",
        "--model",
        str(MODELS_DIR / "baseline.onnx"),
        "--layout",
        layout,
    )
    assert_one_line_error(done, *fragments)


@pytest.mark.parametrize(
    ("labels", "toml", "fragments"),
    [
        ("car\nbus\n", "", ["the model's output has 80 classes but labels file", "names 2"]),
        ("", "", ["labels file", "lists no class names"]),
        (None, "", ["labels file", "no such file"]),
        (
            None,
            '[detector]\nclass_map = { buss = "truck" }\n',
            ["class_map names 'buss', no class of the model (did you mean 'bus'?)"],
        ),
        (
            None,
            "[detector]\nclass_score_thresholds = { persn = 0.3 }\n",
            ["class_score_thresholds names 'persn', no class (did you mean 'person'?)"],
        ),
        (
            None,
            "[detector]\nclass_map = { bus = 3 }\n",
            ["detector.class_map must be a table of strings"],
        ),
        (
            None,
            '[detector]\nunmapped = "hide"\n',
            ['detector.unmapped must be one of "keep", "drop"'],
        ),
        (None, '[experts]\nbaseline_layout = "yolo"\n', ["experts.baseline_layout must be one of"]),
    ],
)
def test_every_wrong_combination_is_one_line(
    ultralytics_coco: Path,
    yolox_nano: Path,
    image: Path,
    tmp_path: Path,
    labels: Optional[str],
    toml: str,
    fragments: List[str],
) -> None:
    model = ultralytics_coco
    if labels is not None or "labels" in " ".join(fragments):
        model = yolox_nano  # no names of its own: the labels file counts
        path = tmp_path / "labels.txt"
        if labels is not None:
            path.write_text(labels)
        toml = f'[detector]\nlabels_file = "{path}"\n' + toml
    args = ["detect", str(image), "--expert", "baseline", "--model", str(model)]
    layout = "yolox" if model == yolox_nano else "yolov8"
    config = write_config(tmp_path, toml) if toml else None
    done = run_onboard(*args, "--layout", layout, *(["--config", config] if config else []))
    assert_one_line_error(done, *fragments)


def test_a_dynamic_ultralytics_export_gets_the_adaptive_plan_at_its_stride(
    tmp_path: Path,
) -> None:
    from onboard.config import default_config
    from onboard.pipeline import detect_frame, open_expert

    candidates = yolov8_candidates([[50, 50, 20, 10]], [one_hot(COCO, 2, 0.9)])
    names = repr(dict(enumerate(COCO_CLASSES)))
    model = constant_detector(
        tmp_path / "dynamic.onnx", candidates, metadata={"names": names, "stride": "32"}
    )
    config = default_config()
    detector = open_expert("bev", config, str(model), "yolov8")
    assert detector.spec.stride_px == 32
    for altitude in (15.0, 47.0, 100.0):
        found = detect_frame(
            detector, np.zeros((720, 1280, 3), np.uint8), altitude, config, gsd_tiles=True
        )
        assert found.plan.tiles == ()
        assert found.plan.input_wh[0] % 32 == 0
        assert found.plan.input_wh[1] % 32 == 0
        assert [detector.decoder.mapped_name(int(c)) for c in found.detections.classes] == ["car"]


def test_a_detr_style_model_runs_without_nms_of_its_own(image: Path, tmp_path: Path) -> None:
    boxes = np.array([[[0.5, 0.5, 0.1, 0.1], [0.2, 0.2, 0.05, 0.05]]])  # normalised cx cy w h
    logits = np.array([[[4.0, -4.0, -4.0], [-4.0, -4.0, -4.0]]])  # query 2: nothing
    names = json.dumps(["car", "truck", "person"])
    model = constant_detector(
        tmp_path / "rtdetr.onnx",
        {"pred_boxes": boxes, "pred_logits": logits},
        input_hw=(640, 640),
        metadata={"onboard.classes": names, "onboard.layout": "detr"},
    )
    (record,) = detect(model, image)
    assert record["class"] == "car"
    assert record["score"] == pytest.approx(1 / (1 + np.exp(-4.0)), rel=1e-5)
    # 0.45–0.55 of a 640 input, letterboxed from 1280: × 2 back to native pixels.
    np.testing.assert_allclose(record["box_xyxy"], [576, 576, 704, 704], atol=1e-3)


def test_a_model_with_nms_in_its_graph_reports_only_its_valid_rows(
    image: Path, tmp_path: Path
) -> None:
    outputs = {
        "num_dets": np.array([[2]]),
        "det_boxes": np.array([[[10, 10, 50, 30], [100, 100, 140, 160], [0, 0, 1, 1]]]),
        "det_scores": np.array([[0.9, 0.8, 0.7]]),
        "det_classes": np.array([[1, 0, 0]]),
    }
    names = json.dumps(["person", "car"])
    model = constant_detector(
        tmp_path / "nms.onnx",
        outputs,
        input_hw=(640, 640),
        metadata={"onboard.classes": names, "onboard.layout": "nms"},
    )
    records = detect(model, image)
    assert [r["class"] for r in records] == ["car", "person"]
    np.testing.assert_allclose(records[0]["box_xyxy"], [20, 20, 100, 60], atol=1e-3)


def test_a_model_with_nms_in_its_graph_needs_its_names(image: Path, tmp_path: Path) -> None:
    outputs = {
        "det_boxes": np.zeros((1, 3, 4)),
        "det_scores": np.zeros((1, 3)),
        "det_classes": np.zeros((1, 3)),
    }
    model = constant_detector(tmp_path / "nms.onnx", outputs, input_hw=(640, 640))
    done = run_onboard(
        "detect", str(image), "--expert", "baseline", "--model", str(model), "--layout", "nms"
    )
    assert_one_line_error(done, "nms.onnx: the model names no classes")


def test_a_yolov8_export_is_recognised_from_its_outputs(
    ultralytics_coco: Path, image: Path
) -> None:
    records = detect(ultralytics_coco, image)  # no --layout, no onboard.layout
    assert records[0]["input"]["layout"] == "yolov8"
    assert records[0]["input"]["classes_from"] == "metadata names"
    assert (records[0]["input"]["channels"], records[0]["input"]["pad_value"]) == ("rgb", 114)


def test_a_raw_yolox_is_not_guessed_and_says_how_to_name_it(yolox_nano: Path, image: Path) -> None:
    done = run_onboard("detect", str(image), "--expert", "baseline", "--model", str(yolox_nano))
    assert_one_line_error(done, "yolox_nano.onnx: output layout", "not recognised from its outputs")


def test_a_yolox_with_decoding_in_its_graph(image: Path, tmp_path: Path) -> None:
    rows = np.zeros((1, 10, 5 + 3))
    rows[0, 0, :5] = [100.0, 60.0, 40.0, 20.0, 0.9]  # decoded: cx, cy, w, h in input pixels
    rows[0, 0, 5 + 2] = 0.9
    names = json.dumps(["car", "van", "person"])
    model = constant_detector(
        tmp_path / "yolox_s.onnx", rows, input_hw=(640, 640), metadata={"onboard.classes": names}
    )
    (record,) = detect(model, image, "--layout", "yolox-decoded")
    assert record["class"] == "person"
    assert record["input"]["channels"] == "bgr"
    np.testing.assert_allclose(record["box_xyxy"], [160, 100, 240, 140], atol=1e-3)


def test_a_model_that_wants_centred_padding_gets_it(image: Path, tmp_path: Path) -> None:
    # 1280 × 720 into 640 × 640: resized 640 × 360, 140 px of padding above and below.
    candidates = yolov8_candidates([[100, 160, 40, 20]], [[0.9]])
    metadata = {
        "onboard.classes": json.dumps(["car"]),
        "onboard.layout": "yolov8",
        "onboard.input": json.dumps({"pad": "centre"}),
    }
    model = constant_detector(
        tmp_path / "c.onnx", candidates, input_hw=(640, 640), metadata=metadata
    )
    (record,) = detect(model, image)
    assert record["input"]["padding"] == "centre"
    # Input box [80, 150, 120, 170] less the 140 px offset, × 2 back to native pixels.
    np.testing.assert_allclose(record["box_xyxy"], [160, 20, 240, 60], atol=1e-3)
    bad = {**metadata, "onboard.input": json.dumps({"pad": "middle"})}
    model = constant_detector(tmp_path / "b.onnx", candidates, input_hw=(640, 640), metadata=bad)
    done = run_onboard("detect", str(image), "--expert", "baseline", "--model", str(model))
    assert_one_line_error(done, "b.onnx: onboard.input pad must be one of")
