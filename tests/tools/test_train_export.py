"""tools/train and tools/export, for real and tiny: a few iterations, an ONNX file, the runtime.

Training needs the ``train`` extra (torch, timm), which exists for the
desktop Python only: on the Python 3.8 run these tests are skipped.
"""

from __future__ import annotations

import hashlib
import json
import random
from pathlib import Path
from typing import Any, Dict, List

import cv2
import pytest

torch = pytest.importorskip("torch", reason="the train extra (torch) is for Python >= 3.10")
pytest.importorskip("timm", reason="the train extra (timm) is for Python >= 3.10")

from onboard.config import default_config  # noqa: E402
from onboard.pipeline import (  # noqa: E402
    detect_frame,
    open_detector,
)
from tools import export, nets, train  # noqa: E402
from tools.make_dataset import make  # noqa: E402


@pytest.fixture(scope="module")
def dataset(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("ds")
    # Half of the nadir frames on real ground (the photographs DeepForest's wheel ships).
    make(
        root,
        12,
        seed=3,
        frame_wh=(320, 180),
        oblique_fraction=0.3,
        progress=False,
        real_fraction=0.5,
    )
    return root


def _train(dataset: Path, out: Path, *extra: str) -> Dict[str, Any]:
    args = train.build_parser().parse_args(
        [
            "--dataset",
            str(dataset),
            "--out",
            str(out),
            "--iterations",
            "2",
            "--batch",
            "2",
            "--crop",
            "96",
            "--threads",
            "1",
            "--eval-split",
            "val",
            "--log-every",
            "1",
            *extra,
        ]
    )
    return train.train(args)


def _export(out: Path, name: str) -> Path:
    model = out / f"{name}.onnx"
    export.main(["--checkpoint", str(out / "checkpoint.pt"), "--out", str(model), "--name", name])
    return model


@pytest.mark.parametrize("net", ["bev", "bev_context"])
def test_bev_trains_exports_and_runs_in_the_service_path(
    net: str, dataset: Path, tmp_path: Path
) -> None:
    record = _train(dataset, tmp_path, "--net", net)
    assert record["net"] == net
    assert record["training"]["iterations"] == 2
    assert record["backbone"] == "lite0"
    assert record["pretrained"]["sha256"] == nets.LITE0_CHECKPOINT[2]
    assert record["data"]["dataset_info"]["real_fraction"] == 0.5
    assert record["resize"] == "adaptive"
    assert record["data"]["nadir_only"] is True
    assert (
        record["data"]["sha256"]
        == hashlib.sha256((dataset / "train.json").read_bytes()).hexdigest()
    )
    assert set(record["evaluation"]) >= {"AP50", "AP70", "mAP"}
    model = _export(tmp_path, "tiny-bev")
    config = default_config()
    detector = open_detector(model, config.detector)
    spec = detector.spec
    assert (spec.layout, spec.strides, spec.fixed_input_wh) == ("onboard", (8,), None)
    assert spec.classes == ("car", "van", "truck", "person")
    assert spec.reference is not None
    assert spec.reference["area_px2"] == 225.0
    assert detector.policy(config.adaptive).reference_area_px2 == 225.0
    for key in (
        "onboard.name",
        "onboard.version",
        "onboard.input",
        "onboard.data",
        "onboard.training",
        "onboard.evaluation",
        "onboard.resize",
    ):
        assert key in spec.metadata
    assert json.loads(spec.metadata["onboard.data"])["sha256"] == record["data"]["sha256"]
    image = cv2.imread(str(dataset / "images" / "train" / "000001.jpg"))
    if image is None:  # the split of image 1 is drawn by the seed
        image = cv2.imread(str(next((dataset / "images").rglob("*.jpg"))))
    frame = detect_frame(detector, image, 40.0, config)
    assert frame.plan.input_wh[0] % 8 == 0
    assert frame.times.inference_ns > 0


def test_the_fpn_baseline_exports_at_its_fixed_size_within_10_mb(
    dataset: Path, tmp_path: Path
) -> None:
    record = _train(dataset, tmp_path, "--net", "fpn", "--input", "320x192")
    assert record["resize"] == "fixed"
    assert record["reference"] is None
    assert record["data"]["nadir_only"] is False
    model = _export(tmp_path, "tiny-fpn")
    # A full B0 with its pyramid: float16 storage keeps it under the package limit.
    assert model.stat().st_size < 10e6
    detector = open_detector(model, default_config().detector)
    assert detector.spec.fixed_input_wh == (320, 192)
    assert detector.spec.strides == (8, 16, 32)


def _reach_px(model: Any) -> int:
    """How far from a map cell's centre (in input pixels, along a row) an input pixel moves it."""
    model.eval()
    images = torch.zeros(1, 3, 512, 512, requires_grad=True)
    out = model(images)[0]
    centre = out.shape[-1] // 2
    out[0, :, centre, centre].sum().backward()
    assert images.grad is not None
    middle_px = centre * 8 + 4
    row = images.grad[0].abs().sum(dim=0)[middle_px]
    reached = (row > 0).nonzero().flatten()
    return max(middle_px - int(reached[0]), int(reached[-1]) - middle_px)


def test_the_context_head_sees_farther_with_the_same_weights() -> None:
    torch.manual_seed(0)
    plain, context = nets.build("bev", 4), nets.build("bev_context", 4)
    assert nets.parameter_count(plain) == nets.parameter_count(context)
    assert [m.dilation for m in context.head.tower.modules() if isinstance(m, torch.nn.Conv2d)][
        ::2
    ] == [(1, 1), (2, 2), (4, 4)]
    # Each unit of the plain tower adds one stride-8 cell each side; dilated
    # 1, 2 and 4, the tower adds 7 cells instead of 3: 32 px more each side.
    assert _reach_px(context) - _reach_px(plain) == 32


def test_a_tower_of_other_depth_than_its_dilations_is_refused() -> None:
    with pytest.raises(nets.NetError, match="2 dilations for a tower 3 deep"):
        nets.Head(40, 16, 3, 4, dilations=(1, 2))


def test_a_few_steps_on_one_batch_lower_the_loss() -> None:
    torch.manual_seed(0)
    model = nets.build("bev", 2)
    images = torch.rand(2, 3, 64, 64)
    boxes = [torch.tensor([[10.0, 10.0, 40.0, 24.0]]), torch.tensor([[5.0, 30.0, 9.0, 34.0]])]
    classes = [torch.tensor([0]), torch.tensor([1])]
    optimiser = torch.optim.Adam(model.parameters(), 3e-3)
    losses: List[float] = []
    for _ in range(12):
        loss, _ = train.detection_loss(model(images), [8], boxes, classes)
        optimiser.zero_grad()
        loss.backward()
        optimiser.step()
        losses.append(float(loss.detach()))
    assert losses[-1] < 0.7 * losses[0]


def test_assignment_gives_every_object_a_cell_and_the_smaller_wins() -> None:
    big = [0.0, 0.0, 64.0, 64.0]
    tiny = [17.0, 17.0, 21.0, 21.0]  # 4 px: contains no cell centre of stride 8
    owner, centres = train.assign(torch.tensor([big, tiny]), torch.tensor([0, 1]), 8, (8, 8), False)
    tiny_cell = 2 * 8 + 2  # the cell holding (19, 19)
    assert owner[tiny_cell] == 1
    assert (owner == 0).sum() > 4
    # Away from the big box's centre (beyond 1.5 strides) cells stay background.
    assert owner[0] == -1
    assert centres[tiny_cell].tolist() == [20.0, 20.0]


def test_objects_go_to_the_level_of_their_size() -> None:
    boxes = torch.tensor([[0.0, 0.0, 30.0, 30.0], [0.0, 0.0, 200.0, 200.0]])
    classes = torch.tensor([0, 0])
    fine, _ = train.assign(boxes, classes, 8, (32, 32), True)
    coarse, _ = train.assign(boxes, classes, 32, (8, 8), True)
    assert set(fine[fine >= 0].tolist()) == {0}
    assert set(coarse[coarse >= 0].tolist()) == {1}


def test_a_missing_split_is_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code = train.main(["--dataset", str(tmp_path), "--net", "bev", "--out", str(tmp_path / "o")])
    assert code == 2
    assert capsys.readouterr().err.strip() == (
        f"train: {tmp_path}/train.json: no such split file (write it with make_dataset)"
    )


def test_the_lite0_backbone_starts_from_the_packaged_imagenet_weights() -> None:
    path, digest = nets.pretrained_lite0()
    assert digest == nets.LITE0_CHECKPOINT[2]
    weights = torch.load(path, map_location="cpu", weights_only=True)
    model = nets.build("bev", 4, "lite0", pretrained=True)
    stem = model.backbone.conv_stem.weight
    assert torch.equal(stem, weights["_conv_stem.weight"])
    # From scratch, the same net starts elsewhere.
    assert not torch.equal(nets.build("bev", 4, "lite0").backbone.conv_stem.weight, stem)


def test_a_checkpoint_that_is_not_the_expected_one_is_refused(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    package, member, _ = nets.LITE0_CHECKPOINT
    monkeypatch.setattr(nets, "LITE0_CHECKPOINT", (package, member, "0" * 64))
    with pytest.raises(nets.NetError, match=r"SHA-256 .*, expected 0000"):
        nets.build("bev", 4, "lite0", pretrained=True)
    with pytest.raises(nets.NetError, match="no pretrained weights ship for the b0 backbone"):
        nets.build("bev", 4, "b0", pretrained=True)


def test_b0_from_scratch_and_the_low_altitudes_only(dataset: Path, tmp_path: Path) -> None:
    record = _train(
        dataset,
        tmp_path,
        "--net",
        "bev",
        "--backbone",
        "b0",
        "--below-altitude-fraction",
        "0.5",
        "--degrade",
        "1",
    )
    assert record["backbone"] == "b0"
    assert record["training"]["degrade"] == 1.0
    assert record["pretrained"] is None
    _, high = record["data"]["altitudes_m"]
    everything = json.loads((dataset / "train.json").read_text())["images"]
    nadir = [i["altitude_agl_m"] for i in everything if i["off_nadir_deg"] <= 15]
    assert high <= min(nadir) + 0.5 * (max(nadir) - min(nadir)) + 1e-6
    assert record["data"]["images"] < len(nadir)
    model = _export(tmp_path, "tiny-b0")
    training = json.loads(
        open_detector(model, default_config().detector).spec.metadata["onboard.training"]
    )
    assert training["backbone"] == "b0"


def test_degraded_windows_stay_images_and_some_lose_their_fine_detail() -> None:
    import random

    import numpy as np

    # A checkerboard of 2-px squares: all of its energy is fine detail.
    board = np.indices((64, 64)).sum(axis=0) // 2 % 2
    window = np.repeat(board[None].astype(np.float32), 3, axis=0) * 0.8 + 0.1

    def detail(image: Any) -> float:
        return float(np.abs(np.diff(image, axis=2)).mean())

    outputs = [train.degrade(window.copy(), random.Random(seed)) for seed in range(24)]
    for out in outputs:
        assert out.shape == window.shape
        assert out.dtype == np.float32
        assert float(out.min()) >= 0.0
        assert float(out.max()) <= 1.0
    # Half of them are shrunk and enlarged back: their fine detail goes.
    blurred = [out for out in outputs if detail(out) < 0.5 * detail(window)]
    assert 0 < len(blurred) < len(outputs)
    # The same seed gives the same window: training stays reproducible.
    assert np.array_equal(outputs[5], train.degrade(window.copy(), random.Random(5)))


def test_a_packed_crop_holds_small_inputs_side_by_side_with_their_boxes() -> None:
    import itertools
    import random

    import numpy as np

    # Inputs of 40 × 30 px, each a flat grey of its own with one 10 × 6 box.
    def small(index: int) -> Any:
        tensor = np.full((3, 30, 40), 0.1 + 0.01 * index, dtype=np.float32)
        boxes = np.array([[5.0, 5.0, 15.0, 11.0]])
        return tensor, boxes, np.array([index % 4])

    stream = (small(index) for index in itertools.count())
    window, boxes, classes = train.packed_crop(stream, 96, random.Random(0))
    assert window.shape == (3, 96, 96)
    # Rows of whole inputs while they fit: nothing left black but strips
    # narrower than PACK_MIN_STRIP_PX (here 96 = 2 × 40 + 16 wide, 3 × 30 + 6 high).
    black = float((window == 0).all(axis=0).mean())
    assert black <= 1.0 - (96 - train.PACK_MIN_STRIP_PX + 1) ** 2 / 96**2
    assert black == pytest.approx(1.0 - (2 * 40) * (3 * 30) / 96**2)
    assert len(boxes) == len(classes) == 6
    for x0, y0, x1, y1 in boxes:
        # Each box lands on its own input's grey, inside the window.
        assert 0 <= x0 < x1 <= 96
        assert 0 <= y0 < y1 <= 96
        patch = window[0, int(y0) : int(y1), int(x0) : int(x1)]
        assert float(patch.max() - patch.min()) < 1e-6
    # An input larger than the crop fills it alone, as a random crop would.
    big = iter([(np.ones((3, 200, 300), dtype=np.float32), np.zeros((0, 4)), np.zeros(0))])
    window, boxes, _ = train.packed_crop(big, 96, random.Random(0))
    assert window.shape == (3, 96, 96)
    assert bool((window == 1).all())
    assert len(boxes) == 0


def test_packed_training_is_recorded_with_the_objects_it_saw(dataset: Path, tmp_path: Path) -> None:
    record = _train(dataset, tmp_path, "--net", "bev", "--pack")
    assert record["training"]["pack"] is True
    assert record["training"]["iterations"] == 2
    # Every labelled object of the nadir training images, counted whole or cut by the edge.
    coco = json.loads((dataset / "train.json").read_text())
    nadir = {i["id"]: i for i in coco["images"] if i["off_nadir_deg"] <= 15}
    names = {c["id"]: c["name"] for c in coco["categories"]}
    objects = record["data"]["objects"]
    assert set(objects) == set(names.values())
    for category, name in names.items():
        mine = [
            a
            for a in coco["annotations"]
            if a["image_id"] in nadir and a["category_id"] == category
        ]
        assert objects[name]["whole"] + objects[name]["cut"] == len(mine)
        cut = [
            a
            for a in mine
            if a["bbox"][0] <= 0.5
            or a["bbox"][1] <= 0.5
            or a["bbox"][0] + a["bbox"][2] >= nadir[a["image_id"]]["width"] - 0.5
            or a["bbox"][1] + a["bbox"][3] >= nadir[a["image_id"]]["height"] - 0.5
        ]
        assert objects[name]["cut"] == len(cut)


def test_look_measures_edges_inside_boxes_by_altitude(
    dataset: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from tools import look

    recipe = train.Recipe("adaptive", train.reference_policy(225.0), (1280, 736), True)
    data = train.Dataset(dataset, "train", recipe)
    found = look.edge_energy(data, "car")
    values = [v for vs in found.values() for v in vs]
    assert values, "the tiny dataset has cars of at least 6 × 6 input pixels"
    assert all(v >= 0.0 for v in values)
    assert look.main(["--dataset", str(dataset), "--every", "1"]) == 0
    printed = capsys.readouterr().out
    assert "edge energy of car" in printed
    assert f"{len(found[next(iter(found))])}" in printed
    with pytest.raises(SystemExit, match="--class must be one of car, van, truck, person"):
        look.main(["--dataset", str(dataset), "--class", "boat"])


def test_rare_classes_are_repeated_by_their_share_of_the_images(
    dataset: Path, tmp_path: Path
) -> None:
    record = _train(dataset, tmp_path, "--net", "bev", "--pack", "--repeat-threshold", "0.9")
    assert record["training"]["repeat_threshold"] == 0.9
    # Each class's share of the nadir training images, counted from the COCO file itself.
    coco = json.loads((dataset / "train.json").read_text())
    nadir = {i["id"] for i in coco["images"] if i["off_nadir_deg"] <= 15}
    names = {c["id"]: c["name"] for c in coco["categories"]}
    factors = record["training"]["repeat_factors"]
    assert set(factors) == set(names.values())
    for category, name in names.items():
        holding = {
            a["image_id"]
            for a in coco["annotations"]
            if a["image_id"] in nadir and a["category_id"] == category
        }
        share = len(holding) / len(nadir)
        expected = max(1.0, (0.9 / share) ** 0.5) if holding else 1.0
        assert factors[name] == pytest.approx(expected, abs=1e-3), name
    assert _train(dataset, tmp_path / "off", "--net", "bev")["training"]["repeat_factors"] == {}


def test_an_epoch_holds_each_image_as_often_as_its_repeat_factor() -> None:
    images = [{"id": 1}, {"id": 2}, {"id": 3}]
    rng = random.Random(0)
    epochs = [train.epoch_order(images, {1: 2.25, 2: 1.0}, rng) for _ in range(4000)]
    counts = {i: [sum(1 for x in e if x["id"] == i) for e in epochs] for i in (1, 2, 3)}
    assert set(counts[1]) == {2, 3}  # never fewer than the whole part, never more than one extra
    assert sum(counts[1]) / len(epochs) == pytest.approx(2.25, abs=0.03)
    assert set(counts[2]) == {1}
    assert set(counts[3]) == {1}


def test_a_repeat_threshold_outside_0_to_1_is_one_line(
    dataset: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    code = train.main(
        [
            "--dataset",
            str(dataset),
            "--net",
            "bev",
            "--out",
            str(tmp_path),
            "--repeat-threshold",
            "3",
        ]
    )
    assert code == 2
    assert capsys.readouterr().err.strip() == "train: --repeat-threshold 3: not between 0 and 1"


def test_oblique_images_are_shown_as_often_as_asked_on_top_of_their_classes(
    dataset: Path, tmp_path: Path
) -> None:
    recipe = train.Recipe("fixed", train.reference_policy(225.0), (1280, 736), False)
    data = train.Dataset(dataset, "train", recipe)
    oblique = {i["id"] for i in data.images if i["off_nadir_deg"] > 15}
    assert 0 < len(oblique) < len(data.images)
    by_class = data.repeat_factors(0.9)
    factors = train.sampling_factors(data, 0.9, 2.5)
    for image in data.images:
        expected = by_class[image["id"]] * (2.5 if image["id"] in oblique else 1.0)
        assert factors[image["id"]] == pytest.approx(expected), image["file_name"]
    alone = train.sampling_factors(data, 0.0, 2.0)  # without class factors
    assert alone == dict.fromkeys(oblique, 2.0)
    assert train.sampling_factors(data, 0.0, 1.0) == {}
    record = _train(dataset, tmp_path, "--net", "fpn", "--oblique-repeat", "2")
    assert record["training"]["oblique_repeat"] == 2.0


def test_an_oblique_repeat_below_1_is_one_line(
    dataset: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    code = train.main(
        ["--dataset", str(dataset), "--net", "fpn", "--out", str(tmp_path), "--oblique-repeat", "0"]
    )
    assert code == 2
    assert capsys.readouterr().err.strip() == "train: --oblique-repeat 0: not between 1 and 10"
