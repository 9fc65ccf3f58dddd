"""`bench fleet` on a short run: three vehicle processes, two stations, peer-to-peer and
through `onboard router`, the rogue publications, the router's restart."""

from __future__ import annotations

import json
import math
import subprocess
import sys

from tests.helpers import ROOT


def test_a_short_fleet_run_delivers_refuses_and_comes_back() -> None:
    done = subprocess.run(
        [
            sys.executable, "-m", "tools.bench_fleet", "--seconds", "2", "--direct-seconds",
            "1", "--restart-window-s", "12", "--json",
        ],
        cwd=str(ROOT),
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    result = json.loads(done.stdout.splitlines()[-1])
    direct, routed = result["direct"], result["router"]
    # Every sequence number at every station: 3 vehicles x 10 Hz x the window x 2.
    assert direct["expected"] == 3 * 10 * 1 * 2
    assert routed["expected"] == 3 * 10 * 2 * 2
    assert direct["lost"] == 0
    assert routed["lost"] == 0
    assert routed["p50_ms"] > 0
    assert routed["refused_sent"] > 0
    assert routed["refused_arrived"] == 0
    first, last = routed["back_after_kill_s"]
    assert 0 < first <= last
    assert math.isfinite(last), "a station never heard a vehicle after the restart"
