"""`onboard bench`: both bundled experts over the same simulated survey, figures printed."""

from __future__ import annotations

import json

from onboard.config import default_config
from onboard.core.resize import plan_for_altitude
from onboard.pipeline import open_expert
from tests.helpers import run_onboard


def test_json_report_has_both_experts_and_their_ratio() -> None:
    done = run_onboard("bench", "--frames", "2", "--json")
    assert done.returncode == 0, done.stderr
    report = json.loads(done.stdout)
    assert report["speedup"] == report["fps_adaptive"] / report["fps_baseline"]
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


def test_text_report_and_bad_frames() -> None:
    done = run_onboard("bench", "--frames", "2")
    assert done.returncode == 0, done.stderr
    assert "speedup (fps adaptive / fps baseline)" in done.stdout
    assert "  bev " in done.stdout
    assert "  baseline " in done.stdout
    bad = run_onboard("bench", "--frames", "1")
    assert bad.returncode == 2
    assert bad.stderr.strip() == "onboard bench: --frames must be at least 2, got 1"
