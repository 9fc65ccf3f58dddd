"""tools/evaluate: the reference COCO AP, per altitude bin, and the plots."""

from __future__ import annotations

import json
import math
import random
from pathlib import Path
from typing import Any, Dict, List

import cv2
import numpy as np
import pytest

from onboard.core.boxes import match_boxes
from tools.evaluate import (
    SIZE_LABELS,
    by_altitude,
    coco_scores,
    false_kinds,
    input_sides,
    main,
    vehicle_scores,
)


def ground_truth() -> Dict[str, Any]:
    images: List[Dict[str, Any]] = []
    annotations: List[Dict[str, Any]] = []
    for i, altitude in enumerate([12.0, 30.0, 60.0, 90.0, 110.0], 1):
        images.append(
            {
                "id": i,
                "width": 1280,
                "height": 720,
                "file_name": f"{i}.jpg",
                "altitude_agl_m": altitude,
            }
        )
        for k in range(4):
            annotations.append(
                {
                    "id": len(annotations) + 1,
                    "image_id": i,
                    "category_id": 1,
                    "bbox": [100.0 + 200 * k, 100.0, 60.0, 30.0],
                    "area": 1800.0,
                    "iscrowd": 0,
                }
            )
    return {"images": images, "annotations": annotations, "categories": [{"id": 1, "name": "car"}]}


def perfect(gt: Dict[str, Any]) -> List[Dict[str, Any]]:
    return [
        {"image_id": a["image_id"], "category_id": 1, "bbox": a["bbox"], "score": 0.9}
        for a in gt["annotations"]
    ]


def test_false_boxes_are_told_apart_by_what_they_lie_on() -> None:
    # Two buses in a row; a third vehicle far off; a fourth box on the road.
    truth = np.array([[0, 0, 120, 30], [130, 0, 250, 30], [400, 400, 424, 410]], dtype=float)
    boxes = np.array(
        [
            [0, 0, 118, 30],  # the first bus, found
            [60, 0, 120, 30],  # its back half again: a duplicate
            [100, 0, 160, 30],  # straddling both buses, overlapping the second most
            [200, 0, 250, 30],  # part of the second bus, too short to match: misplaced
            [600, 600, 624, 610],  # on no vehicle
        ],
        dtype=float,
    )
    scores = np.array([0.9, 0.8, 0.7, 0.6, 0.5])
    pairs = match_boxes(boxes, scores, ["v"] * 5, truth, ["v"] * 3)
    assert pairs == [(0, 0)]
    # The straddling box touches the found bus too: counted with the duplicates.
    assert false_kinds(boxes, truth, pairs) == (2, 1, 1)
    assert false_kinds(boxes, truth[:0], []) == (0, 0, 5)
    assert false_kinds(boxes[:1], truth, pairs) == (0, 0, 0)


def test_perfect_predictions_score_one() -> None:
    gt = ground_truth()
    scores = coco_scores(gt, perfect(gt))
    assert scores["AP50"] == pytest.approx(1.0)
    assert scores["AP70"] == pytest.approx(1.0)
    assert scores["mAP"] == pytest.approx(1.0)


def test_a_shift_fails_the_strict_thresholds_first() -> None:
    gt = ground_truth()
    # Shifted by 12 px of a 60 px box: IoU 0.67 — past 0.5, short of 0.7.
    shifted = [dict(p, bbox=[p["bbox"][0] + 12, *p["bbox"][1:]]) for p in perfect(gt)]
    scores = coco_scores(gt, shifted)
    assert scores["AP50"] == pytest.approx(1.0)
    assert scores["AP70"] == pytest.approx(0.0)
    assert 0.0 < scores["mAP"] < 0.5


def test_per_altitude_bins() -> None:
    gt = ground_truth()
    # Miss everything above 75 m.
    predictions = [p for p in perfect(gt) if p["image_id"] <= 3]
    rows = by_altitude(gt, predictions)
    assert [r["images"] for r in rows] == [1, 1, 1, 1, 1]
    assert [r["AP50"] for r in rows[:3]] == pytest.approx([1.0, 1.0, 1.0])
    assert all(math.isnan(r["AP50"]) or r["AP50"] == 0.0 for r in rows[3:])


def test_input_sizes_follow_the_resizer() -> None:
    sides = input_sides(ground_truth())
    assert sides == sorted(sides)  # higher: larger input, as the plan says
    assert len(set(sides)) > 1


def test_the_command_prints_the_table_and_writes_plots(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    gt = ground_truth()
    (tmp_path / "gt.json").write_text(json.dumps(gt))
    rng = random.Random(1)
    noisy = [dict(p, bbox=[v + rng.uniform(-3, 3) for v in p["bbox"]]) for p in perfect(gt)]
    (tmp_path / "pred.json").write_text(json.dumps(noisy))
    (tmp_path / "times.json").write_text(json.dumps({"320": 4.0, "640": 9.0}))
    assert (
        main(
            [
                "--dataset",
                str(tmp_path / "gt.json"),
                "--predictions",
                str(tmp_path / "pred.json"),
                "--out",
                str(tmp_path / "out"),
                "--times",
                str(tmp_path / "times.json"),
            ]
        )
        == 0
    )
    printed = capsys.readouterr().out
    assert "AP50" in printed
    assert "0–25 m" in printed
    for name in ("ap50_by_altitude.png", "input_sizes.png"):
        image = cv2.imread(str(tmp_path / "out" / name))
        assert image is not None
        assert image.shape[0] > 100
    results = json.loads((tmp_path / "out" / "results.json").read_text())
    assert results["overall"]["AP50"] == pytest.approx(1.0)


def test_bad_input_is_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    gt = ground_truth()
    (tmp_path / "gt.json").write_text(json.dumps(gt))
    (tmp_path / "pred.json").write_text(
        json.dumps([{"image_id": 77, "category_id": 1, "bbox": [0, 0, 1, 1], "score": 1}])
    )
    assert (
        main(["--dataset", str(tmp_path / "gt.json"), "--predictions", str(tmp_path / "pred.json")])
        == 2
    )
    assert "image_id 77 is not in" in capsys.readouterr().err
    assert (
        main(
            [
                "--dataset",
                str(tmp_path / "missing.json"),
                "--predictions",
                str(tmp_path / "pred.json"),
            ]
        )
        == 2
    )
    assert "missing.json: no such dataset file" in capsys.readouterr().err


def nadir_test_frames(out: Path, count: int, seed: int) -> Dict[str, Any]:
    """``count`` small nadir frames of the synthetic world, all in the test split."""
    from tools.make_dataset import make

    return make(
        out,
        count,
        seed=seed,
        oblique_fraction=0.0,
        splits=(0.0, 0.0, 1.0),
        frame_wh=(640, 360),
        progress=False,
    )


def test_a_model_on_labelled_imagery_at_its_gsd(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """`evaluate --format dota`: the GSD line is the scale; the same as the frame's altitude."""
    made = nadir_test_frames(tmp_path / "synth", 4, seed=6)
    dota = tmp_path / "dota"
    (dota / "images").mkdir(parents=True)
    (dota / "labelTxt").mkdir()
    names = {1: "small-vehicle", 2: "van", 3: "large-vehicle", 4: "person"}
    for image in made["images"]:
        stem = f"P{image['id']:04d}"
        cv2.imwrite(
            str(dota / "images" / f"{stem}.png"),
            cv2.imread(str(tmp_path / "synth" / image["file_name"])),
        )
        lines = [f"gsd:{image['gsd_m_per_px']}" if image["id"] != 4 else "gsd:null"]
        for a in made["annotations"]:
            if a["image_id"] == image["id"]:
                x, y, w, h = a["bbox"]
                corners = f"{x} {y} {x + w} {y} {x + w} {y + h} {x} {y + h}"
                lines.append(f"{corners} {names[a['category_id']]} 0")
        (dota / "labelTxt" / f"{stem}.txt").write_text("\n".join(lines) + "\n")
    assert main(["--format", "dota", "--root", str(dota), "--out", str(tmp_path / "out")]) == 0
    printed = capsys.readouterr().out
    assert "on 3 images" in printed
    assert "1 images without altitude, GSD or pseudo-altitude left out" in printed
    by_gsd = json.loads((tmp_path / "out" / "results.json").read_text())["overall"]
    # The same three frames as COCO with their altitudes: the same boxes, the same AP.
    coco = dict(made, images=[i for i in made["images"] if i["id"] != 4])
    for image in coco["images"]:
        image["file_name"] = f"images/P{image['id']:04d}.png"
    (dota / "coco.json").write_text(json.dumps(coco))
    assert (
        main(["--format", "coco", "--root", str(dota / "coco.json"), "--out", str(tmp_path / "o2")])
        == 0
    )
    by_altitude = json.loads((tmp_path / "o2" / "results.json").read_text())["overall"]
    assert by_gsd["AP50"] == pytest.approx(by_altitude["AP50"], abs=1e-9)
    assert math.isfinite(by_gsd["AP50"])


def test_a_vehicle_named_wrongly_is_found_as_a_vehicle_and_scored_by_its_size() -> None:
    """Car, van and truck merge into one class; the size bins are COCO's area ranges."""
    categories = [{"id": k, "name": n} for k, n in enumerate(("car", "van", "truck", "person"), 1)]
    boxes = {  # (category, box): a van of 40 × 20 px, a truck of 120 × 30, a car of 10 × 6
        1: (2, [100.0, 100.0, 40.0, 20.0]),
        2: (3, [300.0, 100.0, 120.0, 30.0]),
        3: (1, [600.0, 100.0, 10.0, 6.0]),
        4: (4, [700.0, 100.0, 4.0, 8.0]),
    }
    annotations = [
        # A file's "area" is not trusted for the size: the box's is used.
        {"id": k, "image_id": 1, "category_id": c, "bbox": b, "area": 921600.0, "iscrowd": 0}
        for k, (c, b) in boxes.items()
    ]
    truth = {
        "images": [{"id": 1, "width": 1280, "height": 720, "file_name": "1.jpg"}],
        "annotations": annotations,
        "categories": categories,
    }
    # The van and the truck are found but called cars; the small car is missed; the person found.
    predictions = [
        {"image_id": 1, "category_id": 1, "bbox": boxes[1][1], "score": 0.9},
        {"image_id": 1, "category_id": 1, "bbox": boxes[2][1], "score": 0.8},
        {"image_id": 1, "category_id": 4, "bbox": boxes[4][1], "score": 0.7},
    ]
    per_class = coco_scores(truth, predictions)["AP50_by_class"]
    assert per_class == {"car": 0.0, "van": 0.0, "truck": 0.0, "person": pytest.approx(1.0)}
    vehicles = vehicle_scores(truth, predictions)
    # Two of the three vehicles, found with the highest scores: AP50 of COCO's 101-point curve.
    assert 0.6 < vehicles["AP50"] < 0.7
    by_size = vehicles["AP50_by_size"]
    assert list(by_size) == list(SIZE_LABELS)
    assert by_size["0–16 px"] == 0.0  # the 10 × 6 car (√60 px), missed
    assert by_size["16–32 px"] == pytest.approx(1.0)  # the van, √800 px
    assert by_size["32–96 px"] == pytest.approx(1.0)  # the truck, √3600 px
    assert math.isnan(by_size["≥ 96 px"])  # none that large
    nothing = vehicle_scores(truth, [predictions[2]])  # only the person: no vehicle predicted
    assert math.isnan(nothing["AP50"])


def _table(printed: str) -> Dict[str, List[str]]:
    """The per-image rows of the stills table, by image name."""
    rows = {}
    for line in printed.splitlines():
        fields = line.split()
        if len(fields) == 13 and fields[0].endswith((".jpg", ".png", ".JPG")):
            rows[fields[0]] = fields
    return rows


def test_a_users_yolo_labels_judged_image_by_image_and_drawn(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Our synthetic frames relabelled as a user's YOLO set: recall, precision and AP50 per
    image and per set, the scale from a sidecar, every image drawn."""
    made = nadir_test_frames(tmp_path / "synth", 3, seed=11)
    yolo = tmp_path / "yolo"
    yolo.mkdir()
    names = {1: "car", 2: "van", 3: "bus", 4: "person"}
    (yolo / "classes.txt").write_text("\n".join(names.values()) + "\n")
    sidecar: Dict[str, Any] = {"images": {}}
    for image in made["images"]:
        stem = f"img{image['id']}"
        cv2.imwrite(
            str(yolo / f"{stem}.png"), cv2.imread(str(tmp_path / "synth" / image["file_name"]))
        )
        lines = []
        for a in made["annotations"]:
            if a["image_id"] == image["id"]:
                x, y, w, h = a["bbox"]
                centre = f"{(x + w / 2) / 640} {(y + h / 2) / 360}"
                lines.append(f"{a['category_id'] - 1} {centre} {w / 640} {h / 360}")
        (yolo / f"{stem}.txt").write_text("\n".join(lines) + "\n")
        sidecar["images"][f"{stem}.png"] = {"gsd_m_per_px": image["gsd_m_per_px"]}
    (tmp_path / "sidecar.json").write_text(json.dumps(sidecar))
    drawn = tmp_path / "drawn"
    args = ["--format", "yolo", "--root", str(yolo), "--sidecar", str(tmp_path / "sidecar.json")]
    assert main([*args, "--expert", "auto", "--draw", str(drawn)]) == 0
    printed = capsys.readouterr().out
    rows = _table(printed)
    assert sorted(rows) == ["img1.png", "img2.png", "img3.png"]
    vehicles = {1, 2, 3}
    for image in made["images"]:
        _, route, _, truth, boxes, found, recall = rows[f"img{image['id']}.png"][:7]
        assert route == "bev"  # nadir with a GSD: the BEV expert on the frame
        labelled = sum(
            1
            for a in made["annotations"]
            if a["image_id"] == image["id"] and a["category_id"] in vehicles
        )
        assert int(truth) == labelled
        assert int(found) <= min(int(truth), int(boxes))
        # Every false box is of one kind: duplicate, misplaced or on no vehicle.
        assert sum(int(k) for k in rows[f"img{image['id']}.png"][10:]) == int(boxes) - int(found)
        if int(truth):
            assert float(recall) == pytest.approx(int(found) / int(truth), abs=0.006)
        assert (drawn / f"img{image['id']}.png").is_file()
    assert "set all     : 3 images" in printed
    # Without the sidecar's scale, auto sends the frames to the baseline (no altitude).
    assert main(["--format", "yolo", "--root", str(yolo), "--expert", "auto"]) == 0
    assert {r[1] for r in _table(capsys.readouterr().out).values()} == {"baseline"}
    # A sidecar that is no sidecar is one line.
    (tmp_path / "bad.json").write_text("[1, 2]")
    assert main([*args[:4], "--sidecar", str(tmp_path / "bad.json")]) == 2
    assert "bad.json: a sidecar is" in capsys.readouterr().err


def test_real_oblique_photos_go_to_the_ground_plane_and_find_more_than_the_baseline(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """The three oblique DJI photos of ../shared/realdata (41°, 49°, 58° off nadir from
    120 m, their pose from their own XMP): the ground plane finds more of their labelled
    traffic than the baseline expert."""
    from tests.helpers import ROOT, real_file

    root = real_file("images/jekhor/DJI_0020.JPG").parent
    sidecar = ROOT / "tools" / "real_sets" / "jekhor.json"
    args = ["--format", "yolo", "--root", str(root), "--sidecar", str(sidecar)]
    assert main([*args, "--expert", "auto"]) == 0
    auto = _table(capsys.readouterr().out)
    off = tmp_path / "off.toml"
    off.write_text("[experts]\nground_plane = false\n")
    assert main([*args, "--expert", "auto", "--config", str(off)]) == 0
    baseline = _table(capsys.readouterr().out)
    oblique = ("DJI_0019.JPG", "DJI_0020.JPG", "DJI_0031.JPG")
    assert {auto[n][1] for n in oblique} == {"ground"}
    assert {baseline[n][1] for n in oblique} == {"baseline"}
    truth = sum(int(auto[n][3]) for n in oblique)
    on_ground = sum(int(auto[n][5]) for n in oblique)
    by_baseline = sum(int(baseline[n][5]) for n in oblique)
    assert on_ground > by_baseline
    assert on_ground >= 0.5 * truth  # the goal: recall 0.5 on labelled traffic
    # The labels leave parked cars out: no precision is claimed for these photos.
    assert {auto[n][7] for n in oblique} == {"—"}
