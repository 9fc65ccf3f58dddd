"""`bench resize`: the BEV expert's shrink against INTER_AREA, both in the same run."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from tools import bench_resize


def test_both_resizes_and_the_baseline_run_the_same_frames(
    capsys: pytest.CaptureFixture[str],
) -> None:
    assert bench_resize.main(["--frames", "2", "--json"]) == 0
    survey = json.loads(capsys.readouterr().out)["survey"]
    assert set(survey) == {"INTER_AREA", "shrink", "baseline"}
    for row in survey.values():
        assert row["total_ms"] >= row["resize_ms"] > 0
        assert 0.0 <= row["recall"] <= 1.0
        assert 0.0 <= row["precision"] <= 1.0
    text = bench_resize.report({"survey": survey}, 2)
    assert all(f"  {name} " in text for name in ("INTER_AREA", "shrink", "baseline"))
    assert "shrink against INTER_AREA: resize" in text


def test_bad_arguments_are_one_line(tmp_path: Path) -> None:
    with pytest.raises(SystemExit, match=r"--frames must be >= 2"):
        bench_resize.main(["--frames", "1"])
    with pytest.raises(SystemExit, match=r"no test\.json"):
        bench_resize.main(["--dataset", str(tmp_path)])
