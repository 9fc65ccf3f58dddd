"""Dataset readers on small files written by hand in each real format; filters and splits."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Dict

import cv2
import numpy as np
import pytest

from onboard.config import default_config
from onboard.core.gsd import ground_sample_distance
from onboard.core.resize import policy_target_gsd_m_per_px
from tools.dataset_splits import height_split, is_birds_eye, pseudo_altitude_m
from tools.datasets import (
    DatasetError,
    add_pseudo_altitudes,
    bev_only,
    main,
    read_coco,
    read_uavdt,
    read_visdrone,
    read_voc,
    read_yolo,
)

DEFAULTS = default_config()


def write_image(path: Path, width: int = 64, height: int = 48) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(path), np.zeros((height, width, 3), np.uint8))


def test_visdrone(tmp_path: Path) -> None:
    write_image(tmp_path / "images" / "0000001_00000_d_0000001.jpg", 96, 54)
    (tmp_path / "annotations").mkdir()
    (tmp_path / "annotations" / "0000001_00000_d_0000001.txt").write_text(
        "684,8,273,116,0,0,0,0\n"  # ignored region
        "406,119,265,70,1,4,0,0\n"  # car
        "255,22,119,128,1,5,0,1\n"  # van
        "1,1,10,10,1,11,0,0\n"  # others: not an object to learn
        "30,40,5,12,1,1,0,0,\n"  # pedestrian, trailing comma as in the files
    )
    dataset = read_visdrone(tmp_path)
    assert dataset["images"][0]["width"] == 96
    boxes = [(a["category_id"], a["bbox"]) for a in dataset["annotations"]]
    assert boxes == [(4, [406, 119, 265, 70]), (5, [255, 22, 119, 128]), (1, [30, 40, 5, 12])]
    names = {c["id"]: c["name"] for c in dataset["categories"]}
    assert names[4] == "car"
    assert 0 not in names


def test_visdrone_malformed_line_names_file_and_line(tmp_path: Path) -> None:
    write_image(tmp_path / "images" / "a.jpg")
    (tmp_path / "annotations").mkdir()
    (tmp_path / "annotations" / "a.txt").write_text("1,2,3,4,1,4,0,0\n1,2,x,4,1,4,0,0\n")
    with pytest.raises(DatasetError, match=r"a\.txt:2: not a number"):
        read_visdrone(tmp_path)


def test_uavdt_with_attributes(tmp_path: Path) -> None:
    for frame in (1, 2):
        write_image(tmp_path / "M0101" / f"img{frame:06d}.jpg", 108, 54)
    write_image(tmp_path / "M0203" / "img000001.jpg", 108, 54)
    (tmp_path / "M0101_gt_whole.txt").write_text(
        "1,1,579,2,20,38,1,1,1\n2,1,580,3,20,38,1,1,1\n2,4,10,10,60,20,1,1,2\n"
    )
    (tmp_path / "M0101_attr.txt").write_text("1,0,0,0,0,1,0,0,1\n")  # daylight, high-alt, bird
    (tmp_path / "M0203_gt_whole.txt").write_text("1,7,5,5,30,20,1,1,3\n")
    (tmp_path / "M0203_attr.txt").write_text("0,1,0,1,0,0,1,0,0\n")  # night, low-alt, front
    dataset = read_uavdt(tmp_path)
    assert [i["file_name"] for i in dataset["images"]] == [
        "M0101/img000001.jpg",
        "M0101/img000002.jpg",
        "M0203/img000001.jpg",
    ]
    assert [i["view"] for i in dataset["images"]] == ["bird", "bird", "front"]
    assert dataset["images"][0]["altitude_class"] == "high"
    assert [a["image_id"] for a in dataset["annotations"]] == [1, 2, 2, 3]
    assert [a["category_id"] for a in dataset["annotations"]] == [1, 1, 2, 3]
    birds, unknown = bev_only(dataset)
    assert len(birds["images"]) == 2
    assert unknown == 0
    assert len(birds["annotations"]) == 3


def test_uavdt_frame_without_image(tmp_path: Path) -> None:
    write_image(tmp_path / "M0101" / "img000001.jpg")
    (tmp_path / "M0101_gt_whole.txt").write_text("9,1,1,1,5,5,1,1,1\n")
    with pytest.raises(DatasetError, match=r"M0101_gt_whole\.txt:1: frame 9 has no image"):
        read_uavdt(tmp_path)


def test_coco_extra_keys_pass_through_and_bev_by_angle(tmp_path: Path) -> None:
    path = tmp_path / "a.json"
    path.write_text(
        json.dumps(
            {
                "images": [
                    {
                        "id": 1,
                        "width": 10,
                        "height": 10,
                        "file_name": "a.jpg",
                        "off_nadir_deg": 3.0,
                    },
                    {
                        "id": 2,
                        "width": 10,
                        "height": 10,
                        "file_name": "b.jpg",
                        "off_nadir_deg": 40.0,
                    },
                    {"id": 3, "width": 10, "height": 10, "file_name": "c.jpg"},
                ],
                "annotations": [],
                "categories": [{"id": 1, "name": "car"}],
            }
        )
    )
    dataset = read_coco(path)
    birds, unknown = bev_only(dataset)
    assert [i["id"] for i in birds["images"]] == [1]
    assert unknown == 1  # no metadata: cannot be told, left out
    assert is_birds_eye({"id": 3}) is None


def test_coco_not_json(tmp_path: Path) -> None:
    path = tmp_path / "broken.json"
    path.write_text("{not json")
    with pytest.raises(DatasetError, match=r"broken\.json: not JSON"):
        read_coco(path)


def test_pseudo_altitude_inverts_method_1() -> None:
    # A car box of exactly the reference area: scale 1, so the image's GSD is the
    # target GSD, and the altitude is where eq. (1) gives that GSD.
    area = DEFAULTS.adaptive.reference_area_px2
    altitude = pseudo_altitude_m([area, area], DEFAULTS.adaptive, DEFAULTS.camera, (1280, 720))
    assert altitude is not None
    gsd = ground_sample_distance(DEFAULTS.camera, altitude).mean_m_per_px
    assert gsd == pytest.approx(policy_target_gsd_m_per_px(DEFAULTS.adaptive))
    # Boxes a quarter the area (half the side): twice the GSD, twice the altitude.
    higher = pseudo_altitude_m([area / 4], DEFAULTS.adaptive, DEFAULTS.camera, (1280, 720))
    assert higher == pytest.approx(2 * altitude)
    assert pseudo_altitude_m([], DEFAULTS.adaptive, DEFAULTS.camera, (1280, 720)) is None


def test_pseudo_altitudes_on_a_dataset_say_what_has_none() -> None:
    dataset: Dict[str, Any] = {
        "images": [
            {"id": 1, "width": 1280, "height": 720},
            {"id": 2, "width": 1280, "height": 720},
        ],
        "annotations": [{"id": 1, "image_id": 1, "category_id": 4, "bbox": [0, 0, 32, 32]}],
        "categories": [{"id": 4, "name": "car"}],
    }
    assert add_pseudo_altitudes(dataset, "car") == 1
    assert "pseudo_altitude_m" in dataset["images"][0]
    assert "pseudo_altitude_m" not in dataset["images"][1]
    with pytest.raises(DatasetError, match="no category named 'bus'"):
        add_pseudo_altitudes(dataset, "bus")


def test_height_splits_follow_the_paper() -> None:
    images = [
        {"id": i, "altitude_agl_m": float(a)}
        for i, a in enumerate([50, 10, 90, 30, 70, 20, 80, 60], 1)
    ]
    images.append({"id": 99})  # no altitude: cannot be placed
    altitudes = lambda split: [i["altitude_agl_m"] for i in height_split(images, split)]  # noqa: E731
    assert altitudes("below25") == [10.0, 20.0]
    assert altitudes("below50") == [10.0, 20.0, 30.0, 50.0]
    assert altitudes("above50") == [60.0, 70.0, 80.0, 90.0]
    assert altitudes("above75") == [80.0, 90.0]
    with pytest.raises(ValueError, match="unknown height split"):
        height_split(images, "middle")


def test_the_command_converts_and_reports(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    write_image(tmp_path / "images" / "a.jpg", 1280, 720)
    (tmp_path / "annotations").mkdir()
    (tmp_path / "annotations" / "a.txt").write_text("10,10,45,23,1,4,0,0\n")
    out = tmp_path / "out.json"
    assert (
        main(
            [
                "convert",
                "--format",
                "visdrone",
                "--root",
                str(tmp_path),
                "--out",
                str(out),
                "--pseudo-altitude",
                "--height-split",
                "below50",
            ]
        )
        == 0
    )
    written = json.loads(out.read_text())
    assert len(written["images"]) == 1
    assert written["images"][0]["altitude_agl_m"] > 0
    assert "pseudo-altitudes: 1 images" in capsys.readouterr().out
    (tmp_path / "annotations" / "a.txt").write_text("10,10\n")
    assert (
        main(["convert", "--format", "visdrone", "--root", str(tmp_path), "--out", str(out)]) == 2
    )
    assert "a.txt:1: expected 8 comma-separated fields" in capsys.readouterr().err


def _dota(root: Path, text: str) -> None:
    write_image(root / "images" / "P0001.png", 200, 100)
    (root / "labelTxt").mkdir(parents=True, exist_ok=True)
    (root / "labelTxt" / "P0001.txt").write_text(text)


def test_dota_quadrilaterals_become_boxes_and_the_gsd_the_scale(tmp_path: Path) -> None:
    from tools.datasets import read_dota, to_service_classes

    _dota(
        tmp_path,
        "imagesource:GoogleEarth\n"
        "gsd:0.146343590398\n"
        "10 20 30 18 32 28 12 30 small-vehicle 0\n"
        "50 40 90 40 90 60 50 60 large-vehicle 1\n"
        "150 50 250 50 250 90 150 90 plane 0\n",  # crosses the right edge: clipped
    )
    dataset = read_dota(tmp_path)
    (image,) = dataset["images"]
    assert image["gsd_m_per_px"] == pytest.approx(0.146343590398)
    assert (image["width"], image["height"]) == (200, 100)
    boxes = [a["bbox"] for a in dataset["annotations"]]
    assert boxes == [[10.0, 18.0, 22.0, 12.0], [50.0, 40.0, 40.0, 20.0], [150.0, 50.0, 50.0, 40.0]]
    mapped = to_service_classes(dataset, ["car", "van", "truck", "person"])
    assert [(a["category_id"]) for a in mapped["annotations"]] == [1, 3]  # the plane is not ours
    assert [c["name"] for c in mapped["categories"]] == ["car", "van", "truck", "person"]


@pytest.mark.parametrize(
    ("text", "fragment"),
    [
        ("gsd:abc\n", "P0001.txt:1: gsd 'abc' is not a number"),
        ("gsd:-1\n", "P0001.txt:1: gsd -1 m/px is not plausible"),
        ("1 2 3 4 car\n", "P0001.txt:1: expected 8 coordinates and a category"),
        ("1 2 3 4 5 6 7 x car 0\n", "P0001.txt:1: not a number"),
    ],
)
def test_a_broken_dota_file_is_one_line_naming_file_and_line(
    tmp_path: Path, text: str, fragment: str
) -> None:
    from tools.datasets import read_dota

    _dota(tmp_path, text)
    with pytest.raises(DatasetError, match=fragment.replace("(", r"\(")):
        read_dota(tmp_path)


def test_gsd_null_leaves_the_image_without_a_scale(tmp_path: Path) -> None:
    from tools.datasets import read_dota

    _dota(tmp_path, "gsd:null\n10 20 30 18 32 28 12 30 small-vehicle 0\n")
    assert "gsd_m_per_px" not in read_dota(tmp_path)["images"][0]


def test_the_lowest_share_of_the_altitude_range() -> None:
    from tools.dataset_splits import below_altitude_fraction

    images = [{"id": i, "altitude_agl_m": a} for i, a in enumerate([5, 20, 33, 40, 62, 120])]
    images.append({"id": 9})  # no altitude: cannot be placed
    # 5–120 m: below 25 % is below 33.75 m, below 50 % below 62.5 m.
    assert [i["id"] for i in below_altitude_fraction(images, 0.25)] == [0, 1, 2]
    assert [i["id"] for i in below_altitude_fraction(images, 0.5)] == [0, 1, 2, 3, 4]
    assert len(below_altitude_fraction(images, 1.0)) == 6
    with pytest.raises(ValueError, match="within"):
        below_altitude_fraction(images, 0.0)


def test_yolo_labels_beside_or_in_a_labels_folder_with_their_names(tmp_path: Path) -> None:
    # Ultralytics' layout: images/ and labels/ side by side, names in data.yaml.
    write_image(tmp_path / "images" / "a.jpg", 200, 100)
    write_image(tmp_path / "images" / "empty.png", 200, 100)  # no label file: background
    (tmp_path / "labels").mkdir()
    (tmp_path / "labels" / "a.txt").write_text("1 0.5 0.5 0.1 0.2\n\n0 0.25 0.75 0.05 0.1\n")
    (tmp_path / "data.yaml").write_text("path: .\nnames:\n  0: car\n  1: bus\n")
    data = read_yolo(tmp_path)
    assert [i["file_name"] for i in data["images"]] == ["images/a.jpg", "images/empty.png"]
    assert [c["name"] for c in data["categories"]] == ["car", "bus"]
    boxes = [(a["category_id"], a["bbox"]) for a in data["annotations"]]
    assert boxes == [(1, [90.0, 40.0, 20.0, 20.0]), (0, [45.0, 70.0, 10.0, 10.0])]
    # darknet's layout: the .txt beside the image, names one a line.
    flat = tmp_path / "flat"
    write_image(flat / "b.jpg", 100, 100)
    (flat / "b.txt").write_text("0 0.5 0.5 0.2 0.2\n")
    (flat / "obj.names").write_text("car\n")
    assert read_yolo(flat)["annotations"][0]["bbox"] == [40.0, 40.0, 20.0, 20.0]
    (flat / "flow.yaml").write_text("names: [car, 'bus']\n")
    assert [c["name"] for c in read_yolo(flat, flat / "flow.yaml")["categories"]] == ["car", "bus"]


@pytest.mark.parametrize(
    ("line", "problem"),
    [
        ("0 0.5 0.5", "expected class cx cy w h"),
        ("x 0.5 0.5 0.1 0.1", "not a number"),
        ("7 0.5 0.5 0.1 0.1", "class 7 has no name"),
        ("0 1.5 0.5 0.1 0.1", "outside [0, 1]"),
    ],
)
def test_a_broken_yolo_line_names_file_and_line(tmp_path: Path, line: str, problem: str) -> None:
    write_image(tmp_path / "a.jpg")
    (tmp_path / "a.txt").write_text("0 0.5 0.5 0.1 0.1\n" + line + "\n")
    (tmp_path / "classes.txt").write_text("car\n")
    with pytest.raises(DatasetError, match=r"a\.txt:2: .*") as raised:
        read_yolo(tmp_path)
    assert problem in str(raised.value)
    (tmp_path / "classes.txt").unlink()
    with pytest.raises(DatasetError, match="no class names"):
        read_yolo(tmp_path)


VOC = """<annotation><filename>{name}</filename><size><width>96</width><height>54</height></size>
<object><name>car</name><difficult>0</difficult>
<bndbox><xmin>11</xmin><ymin>21</ymin><xmax>30</xmax><ymax>30</ymax></bndbox></object>
<object><name>bus</name><difficult>1</difficult>
<bndbox><xmin>1</xmin><ymin>1</ymin><xmax>5</xmax><ymax>5</ymax></bndbox></object>
<object><name>person</name>
<bndbox><xmin>41</xmin><ymin>11</ymin><xmax>44</xmax><ymax>20</ymax></bndbox></object>
</annotation>"""


def test_pascal_voc_xml_with_its_one_based_pixels_and_difficult_objects(tmp_path: Path) -> None:
    write_image(tmp_path / "JPEGImages" / "000001.jpg", 96, 54)
    (tmp_path / "Annotations").mkdir()
    (tmp_path / "Annotations" / "000001.xml").write_text(VOC.format(name="000001.jpg"))
    data = read_voc(tmp_path)
    assert data["images"][0]["file_name"] == "JPEGImages/000001.jpg"
    names = {c["id"]: c["name"] for c in data["categories"]}
    boxes = [(names[a["category_id"]], a["bbox"]) for a in data["annotations"]]
    # xmin 11 is the 11th column: 10 in pixels from 0; the difficult bus is left out.
    assert boxes == [("car", [10.0, 20.0, 20.0, 10.0]), ("person", [40.0, 10.0, 4.0, 10.0])]
    (tmp_path / "Annotations" / "000002.xml").write_text(VOC.format(name="missing.jpg"))
    with pytest.raises(DatasetError, match=r"000002\.xml: its image 'missing\.jpg' is not in"):
        read_voc(tmp_path)
    (tmp_path / "Annotations" / "000002.xml").write_text("<annotation><filename>")
    with pytest.raises(DatasetError, match=r"000002\.xml: not XML"):
        read_voc(tmp_path)


def test_an_image_s_recorded_camera_replaces_the_configured_one_field_by_field() -> None:
    from onboard.config import default_config
    from tools.dataset_splits import recorded_camera

    camera = default_config().camera
    assert recorded_camera(camera, {"id": 1}) is camera
    seen = recorded_camera(camera, {"camera": {"focal_length_mm": 8.0, "lens": "unknown"}})
    assert seen.focal_length_mm == 8.0
    assert seen.sensor_width_mm == camera.sensor_width_mm
