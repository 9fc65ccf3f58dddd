"""TensorRT profiles and the engine manifest (pure): one profile over every input of the
flight, and why a cached engine no longer serves it."""

from __future__ import annotations

import dataclasses
from typing import Any, Dict

from onboard.core.engines import (
    EngineRecord,
    Wanted,
    build_line,
    manifest_text,
    missing,
    parse_manifest,
    profile_for,
    why_stale,
)
from onboard.core.readiness import warm_up_text


def test_one_profile_spans_every_input_and_optimises_for_the_largest() -> None:
    inputs = [(1, 320, 192), (1, 1024, 576), (1, 640, 384), (4, 512, 512)]
    profile = profile_for("images", inputs)
    assert profile.min_nchw == (1, 3, 192, 320)
    assert profile.max_nchw == (4, 3, 576, 1024)
    assert profile.opt_nchw == (4, 3, 512, 512)  # 4 x 512 x 512 pixels: the largest run
    assert profile.provider_options() == {
        "trt_profile_min_shapes": "images:1x3x192x320",
        "trt_profile_opt_shapes": "images:4x3x512x512",
        "trt_profile_max_shapes": "images:4x3x576x1024",
    }


RECORD = EngineRecord(
    expert="bev",
    model_path="/opt/onboard/models/bev.onnx",
    model_sha256="ab" * 32,
    profile={"trt_profile_min_shapes": "x:1x3x64x64", "trt_profile_max_shapes": "x:1x3x96x96"},
    fp16=True,
    tensorrt="8.5.2.2",
    device="NVIDIA Jetson AGX Xavier Developer Kit",
    build_s=182.4,
    inputs=(((1, 64, 64), 182.4), ((1, 96, 96), 0.05)),
    built_utc="2026-12-21T10:00:00Z",
)
WANTED = Wanted("bev", "ab" * 32, dict(RECORD.profile), True, "8.5.2.2", RECORD.device)


def test_the_manifest_reads_back_what_was_written() -> None:
    records, problem = parse_manifest(manifest_text([RECORD]))
    assert problem is None
    assert records == [RECORD]
    assert parse_manifest("{")[1] is not None
    assert "not an onboard.engines/1" in str(parse_manifest('{"schema": "x"}')[1])
    assert "lacks" in str(parse_manifest('{"schema": "onboard.engines/1", "engines": [{}]}')[1])


def test_an_engine_is_stale_when_anything_it_was_built_from_changed() -> None:
    assert why_stale(RECORD, WANTED) is None
    assert why_stale(None, WANTED) == "not built"
    changes = {
        "model_sha256": "the model changed",
        "profile": "input shapes changed",
        "fp16": "tensorrt_fp16 = true",
        "tensorrt": "TensorRT 8.5.2.2, this is 10.3",
        "device": "this is Orin",
    }
    values: Dict[str, Any] = {
        "model_sha256": "cd" * 32,
        "profile": {},
        "fp16": False,
        "tensorrt": "10.3",
        "device": "Orin",
    }
    for field, words in changes.items():
        assert words in str(
            why_stale(RECORD, dataclasses.replace(WANTED, **{field: values[field]}))
        )
    baseline = dataclasses.replace(WANTED, expert="baseline")
    assert missing([RECORD], [WANTED, baseline]) == {"baseline": "not built"}


def test_progress_and_status_lines_say_what_is_built() -> None:
    assert build_line(3, 12, "bev", (1, 1024, 576), 41.27) == (
        "[#####...............] 3/12 bev 1x3x576x1024: 41.3 s"
    )
    assert warm_up_text(3, 12) == "warming up the models: 3/12 input shapes"
    assert warm_up_text(3, 12, "bev: not built") == (
        "building TensorRT engines (bev: not built): 3/12 input shapes"
    )
