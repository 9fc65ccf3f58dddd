"""tools/make_dataset: a COCO dataset with the truth of every frame, reproducible by seed."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import pytest

from tools.make_dataset import make


def test_a_small_dataset_is_coco_with_its_metadata(tmp_path: Path) -> None:
    dataset = make(tmp_path, 12, seed=5, frame_wh=(320, 180), progress=False)
    on_disk = json.loads((tmp_path / "annotations.json").read_text())
    assert on_disk == json.loads(json.dumps(dataset))
    assert [c["name"] for c in on_disk["categories"]] == ["car", "van", "truck", "person"]
    ids = {i["id"] for i in on_disk["images"]}
    for image in on_disk["images"]:
        assert (tmp_path / image["file_name"]).exists()
        assert cv2.imread(str(tmp_path / image["file_name"])).shape == (180, 320, 3)
        assert 5.0 <= image["altitude_agl_m"] <= 120.0
        for key in ("gimbal_pitch_deg", "off_nadir_deg", "gsd_m_per_px", "camera", "split"):
            assert key in image
    for annotation in on_disk["annotations"]:
        assert annotation["image_id"] in ids
        x, y, w, h = annotation["bbox"]
        assert x >= 0
        assert y >= 0
        assert x + w <= 320 + 1e-6
        assert y + h <= 180 + 1e-6
        assert annotation["area"] == pytest.approx(w * h)
    splits = {s: json.loads((tmp_path / f"{s}.json").read_text()) for s in ("train", "val", "test")}
    assert sum(len(s["images"]) for s in splits.values()) == 12
    assert sum(len(s["annotations"]) for s in splits.values()) == len(on_disk["annotations"])


def test_the_same_seed_gives_the_same_dataset(tmp_path: Path) -> None:
    a = make(tmp_path / "a", 6, seed=9, frame_wh=(320, 180), progress=False)
    b = make(tmp_path / "b", 6, seed=9, frame_wh=(320, 180), progress=False)
    c = make(tmp_path / "c", 6, seed=10, frame_wh=(320, 180), progress=False)
    assert a["annotations"] == b["annotations"]
    assert a["images"] == b["images"]
    assert a["images"] != c["images"]


def test_oblique_frames_and_the_altitude_shift(tmp_path: Path) -> None:
    dataset = make(
        tmp_path,
        40,
        seed=2,
        frame_wh=(160, 90),
        oblique_fraction=0.5,
        altitude_shift=True,
        progress=False,
    )
    oblique = [i for i in dataset["images"] if i["off_nadir_deg"] > 15]
    assert 10 <= len(oblique) <= 30
    train = [i["altitude_agl_m"] for i in dataset["images"] if i["split"] == "train"]
    test = [i["altitude_agl_m"] for i in dataset["images"] if i["split"] == "test"]
    assert max(train) <= 60.0
    assert min(test) >= 40.0


def test_a_nadir_boxes_size_follows_the_gsd(tmp_path: Path) -> None:
    dataset = make(tmp_path, 10, seed=4, frame_wh=(640, 360), oblique_fraction=0.0, progress=False)
    for image in dataset["images"]:
        cars = [
            a
            for a in dataset["annotations"]
            if a["image_id"] == image["id"]
            and a["category_id"] == 1
            and a["bbox"][0] > 1
            and a["bbox"][1] > 1
            and a["bbox"][0] + a["bbox"][2] < 639
            and a["bbox"][1] + a["bbox"][3] < 359
        ]
        for car in cars:
            # A car of 3.9–4.9 × 1.7–1.9 m at any heading: its box's diagonal lies
            # between sqrt(L² + W²) (aligned) and L + W (at 45°), at the image's GSD.
            # (The exact check, per axis, is tests/sim/test_camera.py.)
            diagonal_m = (car["bbox"][2] ** 2 + car["bbox"][3] ** 2) ** 0.5 * image["gsd_m_per_px"]
            assert 4.0 < diagonal_m < 7.1


def test_a_lens_blur_changes_the_pixels_and_nothing_else(tmp_path: Path) -> None:
    import numpy as np

    sharp = make(tmp_path / "a", 4, seed=9, frame_wh=(320, 180), progress=False)
    soft = make(tmp_path / "b", 4, seed=9, frame_wh=(320, 180), progress=False, optics_blur_px=1.0)
    assert soft["images"] == sharp["images"]
    assert soft["annotations"] == sharp["annotations"]
    assert soft["info"]["optics_blur_px"] == 1.0
    assert "optics_blur_px" not in sharp["info"]  # the datasets made before it keep their hash
    for image in sharp["images"]:
        a = cv2.imread(str(tmp_path / "a" / image["file_name"])).astype(np.float32)
        b = cv2.imread(str(tmp_path / "b" / image["file_name"])).astype(np.float32)
        assert (
            np.abs(cv2.Laplacian(b, cv2.CV_32F)).mean()
            < np.abs(cv2.Laplacian(a, cv2.CV_32F)).mean()
        )


def test_a_lens_blur_out_of_range_is_one_line() -> None:
    from tools.make_dataset import main

    with pytest.raises(SystemExit, match=r"--optics-blur-px must be within \[0, 5\], got -1"):
        main(["--out", "unused", "--count", "1", "--optics-blur-px", "-1"])
