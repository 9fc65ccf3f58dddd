"""GSD tiles through the real runtime: the bundled BEV expert at a fixed input, and a
constant model whose boxes show how tile seams are handled."""

from __future__ import annotations

import dataclasses
import io
import json
from pathlib import Path
from typing import Any, Mapping

import numpy as np
import pytest

from onboard.bench import survey_frames
from onboard.config import Config, default_config
from onboard.models import MODELS_DIR
from onboard.pipeline import detect_frame, open_expert
from onboard.sim.camera import match_counts
from tests.adapters.onnx_models import constant_detector, onboard_metadata, yolov8_candidates
from tests.helpers import run_onboard
from tools.fixed_input import fix_input_shape

CONFIG = default_config()


def with_fixed_input(config: Config, policy: str) -> Config:
    return dataclasses.replace(
        config, detector=dataclasses.replace(config.detector, fixed_input=policy)
    )


@pytest.fixture(scope="module")
def bev_320(tmp_path_factory: pytest.TempPathFactory) -> Path:
    folder = tmp_path_factory.mktemp("fixed")
    return fix_input_shape(MODELS_DIR / "bev.onnx", folder / "bev-320.onnx", 320, 320)


def test_gsd_tiles_keep_what_the_letterbox_loses_at_altitude(bev_320: Path) -> None:
    detector = open_expert("bev", CONFIG, str(bev_320))
    assert detector.spec.fixed_input_wh == (320, 320)
    high = [f for f in survey_frames(CONFIG, 4) if f.altitude_agl_m > 80]  # 83 and 120 m
    hits = {"tiles": 0, "letterbox": 0}
    for frame in high:
        for policy in hits:
            found = detect_frame(
                detector,
                frame.rendered.image,
                frame.altitude_agl_m,
                with_fixed_input(CONFIG, policy),
                gsd_tiles=True,
            )
            if policy == "tiles":
                assert found.plan.model_runs > 1
                assert found.plan.input_wh == (320, 320)
            hits[policy] += match_counts(found, frame.rendered, detector.decoder.service_classes)[0]
    assert hits["tiles"] > 2 * hits["letterbox"] + 5


def test_a_dynamic_batch_gives_the_tiles_in_one_run_and_the_same_boxes(
    bev_320: Path, tmp_path: Path
) -> None:
    batched = fix_input_shape(MODELS_DIR / "bev.onnx", tmp_path / "bev-b.onnx", 320, 320, 0)
    one_by_one = open_expert("bev", CONFIG, str(bev_320))
    at_once = open_expert("bev", CONFIG, str(batched))
    assert at_once.spec.dynamic_batch
    assert not one_by_one.spec.dynamic_batch
    frame = survey_frames(CONFIG, 4)[-1]  # 120 m
    a = detect_frame(one_by_one, frame.rendered.image, 120.0, CONFIG, gsd_tiles=True)
    b = detect_frame(at_once, frame.rendered.image, 120.0, CONFIG, gsd_tiles=True)
    np.testing.assert_allclose(a.detections.boxes_xyxy, b.detections.boxes_xyxy, atol=1e-3)


def test_boxes_cut_by_an_inner_tile_edge_are_dropped(tmp_path: Path) -> None:
    # Every tile reports one box touching its right edge: only the tiles of the last
    # column, whose right edge is the frame's, keep it.
    candidates = yolov8_candidates([[310, 100, 20, 20]], [[0.9]])
    model = constant_detector(
        tmp_path / "edge.onnx",
        candidates,
        input_hw=(320, 320),
        metadata=onboard_metadata("yolov8", ["car"]),
    )
    detector = open_expert("bev", CONFIG, str(model))
    image = np.full((720, 1280, 3), 90, np.uint8)
    found = detect_frame(detector, image, 120.0, CONFIG, gsd_tiles=True)
    xs = sorted({x for x, _ in found.plan.tiles})
    rows = len({y for _, y in found.plan.tiles})
    assert len(xs) > 1
    assert len(found.detections) == rows
    right = found.plan.native_wh[0]
    np.testing.assert_allclose(found.detections.boxes_xyxy[:, 2], right, atol=1.0)


def test_the_baseline_role_is_never_tiled(tmp_path: Path) -> None:
    candidates = yolov8_candidates([[100, 100, 20, 20]], [[0.9]])
    model = constant_detector(
        tmp_path / "m.onnx",
        candidates,
        input_hw=(320, 320),
        metadata=onboard_metadata("yolov8", ["car"]),
    )
    detector = open_expert("baseline", CONFIG, str(model))
    image = np.full((720, 1280, 3), 90, np.uint8)
    assert detect_frame(detector, image, 120.0, CONFIG).plan.tiles == ()


def test_onboard_plan_prints_the_tiles_of_a_fixed_input_model(bev_320: Path) -> None:
    done = run_onboard("plan", "--sweep", "20:120:50", "--model", str(bev_320))
    assert done.returncode == 0, done.stderr
    assert "runs" in done.stdout
    assert "GSD tiles of 320 × 320 px: 1 to" in done.stdout
    records = json.loads(
        run_onboard("plan", "--altitude-m", "120", "--model", str(bev_320), "--json").stdout
    )
    assert records["model_runs"] == len(records["tiles"]) > 1
    assert records["input_wh"] == [320, 320]


def test_a_fixed_input_bev_expert_flies_and_replays_through_the_service(
    bev_320: Path, tmp_path: Path
) -> None:
    import asyncio

    import jsonschema

    from onboard.replay import compare, flight_messages, read_log
    from onboard.sim.flight import build_sim, fly
    from tests.test_replay import StopAfter
    from tests.test_service import SCHEMAS, loopback_config, loopback_toml

    config = loopback_config(rate_hz=4.0)
    config = dataclasses.replace(
        config,
        experts=dataclasses.replace(config.experts, bev_model=str(bev_320)),
        recorder=dataclasses.replace(
            config.recorder, enabled=True, directory=str(tmp_path / "runs"), image_format="png"
        ),
    )

    class StopAfterBev(StopAfter):
        def put(self, topic: str, message: Mapping[str, Any], data: bytes) -> None:
            if topic == "detections" and message["expert"]["name"] == "bev":
                super().put(topic, message, data)

    async def flight() -> None:
        stopper = StopAfterBev(4)
        run = build_sim(config, seed=0, start_at_s=85.0, extra_sinks=[stopper], zenoh=False)
        run.service.warm_up()
        await fly(run, 120.0, stopper.stop)

    asyncio.run(flight())
    (log,) = (tmp_path / "runs").glob("*.mcap")
    flown = flight_messages(read_log(str(log)))
    check = jsonschema.Draft202012Validator(
        json.loads((SCHEMAS / "detections.schema.json").read_text())
    )
    tiled = [m for m in flown if m["expert"]["name"] == "bev"]
    assert tiled
    for message in flown:
        check.validate(message)
    assert all(m["plan"]["model_runs"] == max(1, len(m["plan"]["tiles"])) > 1 for m in tiled)
    toml = loopback_toml(tmp_path, config, f'[experts]\nbev_model = "{bev_320}"\n')
    done = run_onboard("replay", str(log), "--config", str(toml), "--json")
    assert done.returncode == 0, done.stderr
    replayed = [json.loads(line) for line in done.stdout.splitlines() if line.startswith("{")]
    assert compare(replayed, flown, io.StringIO()) == 1.0
