"""`bench tracks` end to end on a short flight: the simulated world's identities scored by
motmetrics, and the tracker's cost beside the detector's."""

from __future__ import annotations

import json
import subprocess
import sys

from tests.helpers import ROOT


def test_a_short_flight_is_scored_against_the_truths_identities() -> None:
    command = ["--seconds", "5", "--objects", "20", "--pairs", "3", "--json"]
    done = subprocess.run(
        [sys.executable, "-m", "tools.bench_tracks", *command],
        cwd=str(ROOT),
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )
    assert done.returncode == 0, done.stderr
    result = json.loads(done.stdout.splitlines()[-1])
    assert result["flight"]["nadir_frames_scored"] > 0
    vehicles = result["groups"]["vehicles"]
    # The 40 m leg along the road: cars under the camera, matched on the ground.
    assert vehicles["true_objects"] > 0
    assert vehicles["object_frames"] >= vehicles["true_objects"]
    assert 0.0 < vehicles["idf1"] <= 1.0
    assert vehicles["error_median_m"] is not None
    assert vehicles["error_median_m"] < 3.0  # the match distance bounds it
    cost = result["cost"]
    assert cost["tracker_ms"] > 0
    assert cost["ratio"]["pairs"] == 3
    assert 0 < cost["ratio"]["low"] <= cost["ratio"]["median"] <= cost["ratio"]["high"]
    assert "MOTA" in done.stdout
    assert "over 3 pairs   goal <= 2.00 %: " in done.stdout
