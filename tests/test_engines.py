"""`onboard engines` with the real bundled experts in onnxruntime: the profile each expert's
engine is built with, the refusal on a machine without TensorRT, and the listing of a
cache (with TensorRT absent here, the records are the manifest's, written as a build
writes them)."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import List, Tuple

import onnxruntime as ort
import pytest

from onboard.config import default_config
from onboard.core.engines import EngineRecord
from onboard.engines import wanted, warm_up_and_record, write_manifest
from onboard.pipeline import Experts
from tests.helpers import assert_one_line_error, run_onboard

NO_TENSORRT = "TensorrtExecutionProvider" not in ort.get_available_providers()


def config_in(folder: Path) -> Path:
    toml = folder / "onboard.toml"
    toml.write_text(f'[detector]\nengine_cache_dir = "{folder / "trt"}"\n')
    return toml


def test_each_expert_gets_one_profile_over_every_input_it_can_meet() -> None:
    experts = Experts(default_config())
    profiles = experts.profiles()
    for name, (detector, inputs, _) in experts.planned_inputs().items():
        options = profiles[name]
        if detector.spec.fixed_input_wh is not None and not detector.spec.dynamic_batch:
            assert options == {}  # nothing dynamic: TensorRT needs no profile
            continue
        lows = options["trt_profile_min_shapes"].split(":")[1].split("x")
        highs = options["trt_profile_max_shapes"].split(":")[1].split("x")
        assert options["trt_profile_min_shapes"].startswith(detector.spec.input_name + ":")
        assert int(lows[2]) == min(h for _, _, h in inputs)
        assert int(highs[3]) == max(w for _, w, _ in inputs)
    # The adaptive expert's twelve buckets: many shapes, one profile, one engine.
    assert len(experts.planned_inputs()["bev"][1]) > 1
    bev = {k: v.split(":")[1] for k, v in profiles["bev"].items()}
    assert bev["trt_profile_opt_shapes"] == bev["trt_profile_max_shapes"]  # the largest bucket


def test_the_warm_up_times_every_input_and_records_nothing_without_tensorrt(
    tmp_path: Path,
) -> None:
    config = default_config()
    config = dataclasses.replace(
        config, detector=dataclasses.replace(config.detector, engine_cache_dir=str(tmp_path))
    )
    experts = Experts(config)
    lines: List[Tuple[int, int, str]] = []
    _, built = warm_up_and_record(
        experts,
        config,
        line=lambda done, total, expert, shape, s: lines.append((done, total, expert)),
    )
    total = sum(len(inputs) for _, inputs, _ in experts.planned_inputs().values())
    assert [done for done, _, _ in lines] == list(range(1, total + 1))
    assert {expert for _, _, expert in lines} == {"bev", "baseline"}
    if NO_TENSORRT:
        assert built == []
        assert not (tmp_path / "onboard-engines.json").exists()


@pytest.mark.skipif(not NO_TENSORRT, reason="TensorRT is here")
def test_build_without_tensorrt_says_so_in_one_line(tmp_path: Path) -> None:
    done = run_onboard("engines", "build", "--config", str(config_in(tmp_path)))
    assert_one_line_error(done, "onboard engines build: no TensorRT here", "onnxruntime")


def test_list_says_what_is_cached_missing_and_stale(tmp_path: Path) -> None:
    toml = config_in(tmp_path)
    done = run_onboard("engines", "list", "--config", str(toml))
    assert done.returncode == 0, done.stderr
    assert "none cached" in done.stdout
    assert "bev: missing: not built" in done.stdout
    config = default_config()
    config = dataclasses.replace(
        config,
        detector=dataclasses.replace(config.detector, engine_cache_dir=str(tmp_path / "trt")),
    )
    now = {w.expert: w for w in wanted(Experts(config), config)}

    def record(expert: str, sha: str) -> EngineRecord:
        w = now[expert]
        built = "2026-12-21T10:00:00Z"
        inputs = (((1, 64, 64), 95.0),)
        return EngineRecord(
            expert,
            f"{expert}.onnx",
            sha,
            w.profile,
            w.fp16,
            w.tensorrt,
            w.device,
            95.0,
            inputs,
            built,
        )

    write_manifest(config, [record("bev", now["bev"].model_sha256), record("baseline", "0" * 64)])
    done = run_onboard("engines", "list", "--config", str(toml))
    assert done.returncode == 0, done.stderr
    lines = done.stdout.splitlines()
    assert lines[0].startswith("bev: cached; bev.onnx")
    assert lines[1].startswith("baseline: stale: the model changed since it was built")
    listing = json.loads(run_onboard("engines", "list", "--config", str(toml), "--json").stdout)
    assert listing["stale"] == {"bev": None, "baseline": "the model changed since it was built"}

    (tmp_path / "trt" / "onboard-engines.json").write_text("{not json")
    bad = run_onboard("engines", "list", "--config", str(toml))
    assert_one_line_error(bad, "onboard-engines.json: not JSON")
