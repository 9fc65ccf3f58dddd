"""`onboard bench`: both bundled experts over the same simulated survey, figures printed."""

from __future__ import annotations

import json

from onboard.config import default_config
from onboard.core.resize import plan_for_altitude
from onboard.pipeline import open_expert
from tests.helpers import run_onboard


def test_json_report_has_both_experts_and_their_ratio() -> None:
    done = run_onboard("bench", "--frames", "2", "--pairs", "5", "--json")
    assert done.returncode == 0, done.stderr
    report = json.loads(done.stdout)
    assert report["speedup"] == report["fps_adaptive"] / report["fps_baseline"]
    # Paired: passes over the same frames, the two experts alternating.
    paired = report["speedup_paired"]
    assert paired["pairs"] == 5
    assert 0 < paired["low"] <= paired["median"] <= paired["high"]
    for key in ("adaptive", "baseline"):
        expert = report[key]
        assert expert["frames"] == 2
        assert expert["fps"] > 0
        assert expert["inference_ms"] > 0
        assert expert["peak_rss_mb"] > 0
        assert 0.0 <= expert["recall"] <= 1.0
    config = default_config()
    bev = open_expert("bev", config)
    # The adaptive expert ran at the plans of 10 m and 120 m, the model's own reference.
    sizes = [
        plan_for_altitude((1280, 720), a, config.camera, bev.policy(config.adaptive))
        for a in (10.0, 120.0)
    ]
    mean_mpx = sum(p.input_wh[0] * p.input_wh[1] for p in sizes) / 2 / 1e6
    assert report["adaptive"]["mean_input_mpx"] == mean_mpx
    assert report["baseline"]["mean_input_mpx"] == 1280 * 736 / 1e6
    # The oblique path against the baseline on the same frames 45° off nadir: its cost and
    # its ratio stated; every ground plane one of the frame's warmed-up input shapes.
    assert report["oblique_off_nadir_deg"] == 45.0
    ground, baseline = report["oblique_ground"], report["oblique_baseline"]
    assert (ground["expert"], ground["model"]) == ("ground", bev.spec.name)
    assert report["oblique_cost_ratio"] == baseline["fps"] / ground["fps"]
    assert ground["frames"] == baseline["frames"] == 2
    assert 0.0 <= ground["recall"] <= 1.0
    assert ground["warm_up_shapes"] == report["adaptive"]["warm_up_shapes"]


def test_text_report_and_bad_frames() -> None:
    done = run_onboard("bench", "--frames", "2", "--pairs", "1")
    assert done.returncode == 0, done.stderr
    assert "speedup (fps adaptive / fps baseline)" in done.stdout
    assert "over 1 pairs   goal >= 5.00x: not resolved" in done.stdout  # one pair decides nothing
    assert "  bev " in done.stdout
    assert "  baseline " in done.stdout
    assert "  ground " in done.stdout
    assert "ground plane per frame:" in done.stdout
    bad = run_onboard("bench", "--frames", "1")
    assert bad.returncode == 2
    assert bad.stderr.strip() == "onboard bench: --frames must be at least 2, got 1"
    bad = run_onboard("bench", "--pairs", "0")
    assert bad.returncode == 2
    assert bad.stderr.strip() == "onboard bench: --pairs must be within [1, 100], got 0"
