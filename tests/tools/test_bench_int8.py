"""bench int8: float and INT8 passes paired on the same frames, with a verdict per expert
(figures are printed, never asserted: the machine's speed is not a behaviour)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from tools import bench_int8


def test_each_expert_is_paired_against_its_int8_twin(capsys: pytest.CaptureFixture[str]) -> None:
    assert bench_int8.main(["--frames", "2", "--pairs", "2", "--json"]) == 0
    out = capsys.readouterr().out
    reports = json.loads(out[out.index("\n[") + 1 :])
    assert [r["expert"] for r in reports] == ["bev", "baseline"]
    for report in reports:
        assert report["models"] == {
            "fp32": f"{report['expert']}.onnx",
            "int8": f"{report['expert']}.int8.onnx",
        }
        # A B B A: each pair has one pass of each, over the same frames.
        assert [(w["pair"], w["precision"]) for w in report["windows"]] == [
            (0, "fp32"), (0, "int8"), (1, "int8"), (1, "fp32"),
        ]  # fmt: skip
        assert all(w["cpu_ms"] > 0 for w in report["windows"])
        assert report["ratio"]["pairs"] == 2
        # Fewer than MIN_PAIRS pairs never resolve a goal.
        assert report["verdict"] == "not resolved"
    assert out.count("goal >= 1.80x: not resolved") == 2


def test_bad_flags_are_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert bench_int8.main(["--pairs", "0"]) == 2
    assert capsys.readouterr().err == "bench int8: --frames and --pairs must be >= 1\n"
    assert bench_int8.main(["--dataset", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("bench int8: ")
    assert "no test.json" in err
