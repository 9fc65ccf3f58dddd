"""`onboard detect`, run as a user runs it, on a real (small) ONNX model."""

from __future__ import annotations

import json
from pathlib import Path
from typing import List

import cv2
import numpy as np
import pytest

from onboard.config import default_config
from onboard.core.resize import plan_for_altitude
from onboard.pipeline import open_expert
from tests.adapters.onnx_models import constant_detector, onboard_metadata, yolov8_candidates
from tests.helpers import assert_one_line_error, run_onboard


@pytest.fixture
def model(tmp_path: Path) -> Path:
    candidates = yolov8_candidates([[100, 50, 30, 12], [300, 200, 4, 4]], [[0.9, 0.0], [0.0, 0.7]])
    return constant_detector(
        tmp_path / "m.onnx", candidates, metadata=onboard_metadata("yolov8", ["car", "person"])
    )


@pytest.fixture
def image(tmp_path: Path) -> Path:
    path = tmp_path / "frame.png"
    cv2.imwrite(str(path), np.full((720, 1280, 3), 100, np.uint8))
    return path


def test_json_boxes_in_native_pixels(model: Path, image: Path, tmp_path: Path) -> None:
    drawn = tmp_path / "boxes.png"
    done = run_onboard(
        "detect",
        str(image),
        "--altitude-m",
        "50",
        "--model",
        str(model),
        "--json",
        "--draw",
        str(drawn),
    )
    assert done.returncode == 0, done.stderr
    records = json.loads(done.stdout)
    assert [r["class"] for r in records] == ["car", "person"]
    assert set(records[0]) == {
        "image",
        "expert",
        "view",
        "class",
        "model_class",
        "score",
        "box_xyxy",
        "input",
    }
    assert records[0]["input"]["channels"] == "rgb"
    assert records[0]["expert"] == "bev"  # auto: nadir (the default) with an altitude
    assert records[0]["view"] == "frame"
    x0, _, x1, _ = records[0]["box_xyxy"]
    assert x1 - x0 > 30  # enlarged back from the 0.6-scale model input
    assert cv2.imread(str(drawn)).shape == (720, 1280, 3)


def test_text_output(model: Path, image: Path) -> None:
    done = run_onboard("detect", str(image), "--altitude-m", "50", "--model", str(model))
    assert done.returncode == 0, done.stderr
    config = default_config()
    width, height = plan_for_altitude((1280, 720), 50.0, config.camera, config.adaptive).input_wh
    assert (
        f"2 detections by bev (off-nadir 0.0° ≤ 15°): test-model, model input {width} × {height}"
        in done.stdout
    )


@pytest.mark.parametrize(
    ("args", "fragment"),
    [
        (["--expert", "bev", "--model", "MODEL"], "says none: give --altitude-m or --gsd-m"),
        (["--altitude-m", "50", "--off-nadir-deg", "200"], "--off-nadir-deg must be within"),
        (["--altitude-m", "0", "--model", "MODEL"], "--altitude-m must be within (0, 500]"),
        (["--altitude-m", "1e300", "--model", "MODEL"], "--altitude-m must be within (0, 500]"),
        (["--gsd-m", "0", "--model", "MODEL"], "--gsd-m must be within (0, 100]"),
        (["--gsd-m", "nan", "--model", "MODEL"], "--gsd-m must be within (0, 100]"),
        (["--altitude-m", "50", "--model", "nowhere.onnx"], "nowhere.onnx: no such model file"),
    ],
)
def test_bad_arguments_get_one_line(
    model: Path, image: Path, args: List[str], fragment: str
) -> None:
    args = [str(model) if a == "MODEL" else a for a in args]
    assert_one_line_error(run_onboard("detect", str(image), *args), fragment)


def test_an_unreadable_image(model: Path, tmp_path: Path) -> None:
    bad = tmp_path / "bad.png"
    bad.write_bytes(b"nope")
    assert_one_line_error(
        run_onboard("detect", str(bad), "--altitude-m", "50", "--model", str(model)),
        "bad.png: not a readable image",
    )


@pytest.mark.parametrize(
    ("args", "expert"),
    [
        (["--altitude-m", "40"], "bev"),
        (["--altitude-m", "40", "--off-nadir-deg", "40"], "bev on the ground plane"),
        (["--altitude-m", "40", "--off-nadir-deg", "70"], "baseline"),
        ([], "baseline"),  # no altitude: only the baseline can run
        (["--expert", "baseline", "--altitude-m", "40"], "baseline"),
    ],
)
def test_the_bundled_experts_by_choice(image: Path, args: List[str], expert: str) -> None:
    done = run_onboard("detect", str(image), "--json", *args)
    assert done.returncode == 0, done.stderr
    assert isinstance(json.loads(done.stdout), list)
    text = run_onboard("detect", str(image), *args)
    assert f"detections by {expert} " in text.stdout


def test_a_known_gsd_stands_for_the_altitude_that_gives_it(image: Path) -> None:
    """An orthophoto at G m/px is resized as a frame of [camera] at the altitude of that GSD."""
    from onboard.core.gsd import altitude_agl_m_for_gsd

    config = default_config()
    altitude = altitude_agl_m_for_gsd(config.camera, 0.1, (1280, 720))
    by_gsd = run_onboard("detect", str(image), "--gsd-m", "0.1")
    by_altitude = run_onboard("detect", str(image), "--altitude-m", f"{altitude:.9f}")
    assert by_gsd.returncode == 0, by_gsd.stderr
    assert "detections by bev (off-nadir 0.0° ≤ 15°; GSD 0.1 m/px)" in by_gsd.stdout
    # The bundled BEV expert's own reference (225 px²) wins over the config's.
    policy = open_expert("bev", config).policy(config.adaptive)
    plan = plan_for_altitude((1280, 720), altitude, config.camera, policy)
    assert f"model input {plan.input_wh[0]} × {plan.input_wh[1]}" in by_gsd.stdout
    # The same boxes either way (the timing part of the line aside).
    assert by_gsd.stdout.splitlines()[1:] == by_altitude.stdout.splitlines()[1:]


def test_a_drone_photo_with_no_flags_is_seen_as_its_metadata_says() -> None:
    """DJI_0020.JPG (../shared/realdata): 119.7 m above take-off, gimbal at −49°, FC220."""
    from tests.helpers import real_file

    photo = real_file("images/jekhor/DJI_0020.JPG")
    done = run_onboard("detect", str(photo))
    assert done.returncode == 0, done.stderr
    first = done.stdout.splitlines()[0]
    assert "detections by bev on the ground plane" in first
    assert "off-nadir 41.0°" in first
    assert "DJI FC220, f 4.73 mm, sensor 6.17 mm wide" in first
    assert "119.7 m above take-off (the photo's XMP)" in first
    records = json.loads(run_onboard("detect", str(photo), "--json").stdout)
    assert records
    assert {r["view"] for r in records} == {"ground"}
    for record in records:  # boxes in the photo's own pixels
        x0, y0, x1, y1 = record["box_xyxy"]
        assert 0 <= x0 < x1 <= 4000
        assert 0 <= y0 < y1 <= 3000


def test_a_known_gsd_is_square_on_any_image_size(tmp_path: Path) -> None:
    """A 1024 × 808 orthophoto at 0.1 m/px is resized by one GSD across and down (the
    default camera's 16:9 gave 31.4 cm/px across and 22.6 down)."""
    from onboard.core.gsd import altitude_agl_m_for_gsd, camera_for_image, ground_sample_distance

    camera = camera_for_image(default_config().camera, (1024, 808))
    gsd = ground_sample_distance(camera, altitude_agl_m_for_gsd(camera, 0.1, (1024, 808)))
    assert gsd.x_m_per_px == pytest.approx(0.1)
    assert gsd.y_m_per_px == pytest.approx(0.1)
    image = tmp_path / "ortho.png"
    cv2.imwrite(str(image), np.zeros((808, 1024, 3), np.uint8))
    done = run_onboard("detect", str(image), "--gsd-m", "0.1")
    assert done.returncode == 0, done.stderr
    # The bundled expert's 0.19 m/px from 0.1: 1024 × 808 → 539 × 425, to the stride of 8.
    policy = open_expert("bev", default_config()).policy(default_config().adaptive)
    plan = plan_for_altitude((1024, 808), altitude_agl_m_for_gsd(camera, 0.1), camera, policy)
    assert plan.resized_wh[0] / plan.resized_wh[1] == pytest.approx(1024 / 808, rel=0.01)
    assert f"model input {plan.input_wh[0]} × {plan.input_wh[1]}" in done.stdout


def test_a_foreign_models_names_from_labels(tmp_path: Path, image: Path) -> None:
    model = tmp_path / "foreign.onnx"  # an export with no names in its metadata
    constant_detector(model, yolov8_candidates([[160, 90, 40, 20]], [[0.9, 0.0]]), (320, 320))
    labels = tmp_path / "names.txt"
    labels.write_text("auto\nfussgaenger\n")
    flags = ["--expert", "baseline", "--model", str(model), "--layout", "yolov8"]
    done = run_onboard("detect", str(image), *flags, "--labels", str(labels), "--json")
    assert done.returncode == 0, done.stderr
    assert [r["model_class"] for r in json.loads(done.stdout)] == ["auto"]
    assert_one_line_error(
        run_onboard("detect", str(image), "--labels", str(labels)),
        "--labels names the classes of --model",
    )
