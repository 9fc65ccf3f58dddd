"""`onboard gcs --foxglove`: a simulated flight served to Foxglove live, as Foxglove's own
WebSocket client (@foxglove/ws-protocol, tools/mcap_check/live.mjs) receives it — every
channel of the flight log, under its schema name, each message valid against the schema it
advertises and, for Foxglove's, against Foxglove's published one."""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
from pathlib import Path
from typing import Any, Dict

import pytest

from tests.helpers import ROOT, mcap_check_missing, node
from tests.test_systemd_notify import sim_toml

LIVE = ROOT / "tools" / "mcap_check" / "live.mjs"
#: The flight log's channels a ground station can make from what it hears, by schema.
CHANNELS = {
    "/onboard/detections": "onboard.detections/1",
    "/onboard/tracks": "onboard.tracks/1",
    "/onboard/telemetry": "onboard.telemetry/1",
    "/onboard/status": "onboard.status/1",
    "/vehicle/fix": "foxglove.LocationFix",
    "/vehicle/track": "foxglove.LocationFix",
    "/detections/fixes": "foxglove.LocationFixes",
    "/tracks/geojson": "foxglove.GeoJSON",
    "/camera/image": "foxglove.CompressedImage",
    "/camera/annotations": "foxglove.ImageAnnotations",
}

pytestmark = pytest.mark.skipif(
    sys.version_info < (3, 10),
    reason="Foxglove's SDK (onboard gcs --foxglove) needs Python 3.10 or newer",
)


def _report(heard: subprocess.CompletedProcess) -> Dict[str, Any]:
    """The Foxglove client's report (its last line); it exits 0 when connected, all valid."""
    assert heard.returncode == 0, heard.stdout + heard.stderr
    report: Dict[str, Any] = json.loads(heard.stdout.strip().splitlines()[-1])
    return report


def test_foxglove_hears_a_live_flight_on_the_logs_channels(tmp_path: Path) -> None:
    missing = mcap_check_missing()
    if missing is not None:
        # As the second MCAP reader: in CI it must run (tools/dev.py check installs it).
        assert not os.environ.get("CI"), f"Foxglove's WebSocket client cannot run: {missing}"
        pytest.skip(f"Foxglove's WebSocket client cannot run: {missing}")
    toml = sim_toml(tmp_path)
    toml.write_text(toml.read_text().replace("[zenoh]\n", "[zenoh]\nimage_hz = 2.0\n", 1))
    endpoint = re.findall(r'listen = \["([^"]+)"\]', toml.read_text())[0]
    sim = subprocess.Popen(
        [sys.executable, "-m", "onboard", "sim", "--config", str(toml), "--duration", "450"],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
    )  # fmt: skip
    gcs = subprocess.Popen(
        [sys.executable, "-m", "onboard", "gcs", "--connect", endpoint, "--vehicle", "uav-3",
         "--foxglove", "127.0.0.1:0", "--duration", "430"],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
    )  # fmt: skip
    try:
        assert gcs.stdout is not None
        first = gcs.stdout.readline()
        served = re.search(r"ws://127\.0\.0\.1:(\d+)", first)
        assert served, first
        url = f"ws://127.0.0.1:{served.group(1)}"
        # A busy machine warms the models up for minutes before the first frame.
        heard = subprocess.run(
            [str(node()), str(LIVE), url, "240", *CHANNELS],
            capture_output=True, text=True, timeout=300, check=False,
        )  # fmt: skip
        report = _report(heard)
        silent = [t for t in CHANNELS if report["channels"].get(t, {}).get("messages", 0) == 0]
        if silent:
            # Seen twice here (2026-12-25): one channel never reached a client for 240 s
            # while the others flowed, and the next client got it at once. A race of
            # that kind in Foxglove's SDK is foxglove/foxglove-sdk#533 (a subscription
            # taken before the client's sink is registered). The app's user
            # reconnects, and so does this: every channel must reach a client.
            again = subprocess.run(
                [str(node()), str(LIVE), url, "150", *silent],
                capture_output=True, text=True, timeout=200, check=False,
            )  # fmt: skip
            report["channels"].update(
                {t: c for t, c in _report(again).get("channels", {}).items() if t in silent}
            )
    finally:
        sim.terminate()
        gcs.send_signal(signal.SIGINT)  # Ctrl-C, as its user stops it: it says what it served
        gcs_out, _ = gcs.communicate(timeout=60)
        sim.communicate(timeout=60)
    assert report["connected"]
    assert report["server"]["name"] == "onboard gcs"
    channels = report["channels"]
    for topic, schema in CHANNELS.items():
        assert topic in channels, f"{topic} never advertised: {sorted(channels)}"
        assert channels[topic]["schema"] == schema
        assert channels[topic]["encoding"] == "json"
        assert channels[topic]["messages"] >= 1, channels[topic]
        assert channels[topic]["invalid"] == 0, channels[topic]
    assert "0 messages refused" in gcs_out, gcs_out[-2000:]
