"""The Foxglove layout in deploy/ is the one tools/foxglove_layout builds with Foxglove's own
layout types, and every topic and field it shows is one the flight log and a live ground
station have."""

from __future__ import annotations

import json
import re
import sys

import pytest

from tests.helpers import ROOT
from tests.test_foxglove_live import CHANNELS

pytestmark = pytest.mark.skipif(
    sys.version_info < (3, 10), reason="Foxglove's SDK (its layout types) needs Python 3.10+"
)


def test_the_committed_layout_is_the_built_one() -> None:
    from tools import foxglove_layout

    assert foxglove_layout.main(["--check"]) == 0, "run: python3 tools/dev.py tool foxglove_layout"


def test_every_topic_and_field_the_layout_shows_exists() -> None:
    text = (ROOT / "deploy" / "foxglove-layout.json").read_text(encoding="utf-8")
    topics = set(re.findall(r'"(/[a-z_/]+)[".]', text))
    assert topics, "the layout names no topic"
    assert topics <= set(CHANNELS), topics - set(CHANNELS)
    telemetry = json.loads((ROOT / "onboard" / "schemas" / "telemetry.schema.json").read_text())
    vehicle = telemetry["properties"]["vehicle"]["properties"]
    for path in re.findall(r'"/onboard/telemetry\.vehicle\.([a-z_]+)"', text):
        assert path in vehicle, path
