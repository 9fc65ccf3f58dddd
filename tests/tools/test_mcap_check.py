"""The second MCAP reader itself (tools/mcap_check): it finds what Foxglove's tools warn of."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Dict, List

from mcap.writer import Writer

from onboard.adapters.recorder import SCHEMA_DIR
from onboard.core import foxglove
from tests.helpers import second_reader


def _write(path: Path, messages: List[Dict[str, Any]], faulty: bool = False) -> None:
    """LocationFix messages on two channels, and a raw channel; ``faulty``: the schema
    recorded twice, the raw channel's format not named."""
    schema = (SCHEMA_DIR / "foxglove" / "LocationFix.json").read_bytes()
    with open(path, "wb") as stream:
        writer = Writer(stream)
        writer.start(profile="", library="test")
        first = writer.register_schema("foxglove.LocationFix", "jsonschema", schema)
        second = (
            writer.register_schema("foxglove.LocationFix", "jsonschema", schema)
            if faulty
            else first
        )
        fixes = writer.register_channel("/fix", "json", first)
        other = writer.register_channel("/other", "json", second)
        raw = writer.register_channel(
            "/raw", "mavlink", 0, {} if faulty else {"format": "MAVLink v2 frames"}
        )
        for m in messages:
            channel = {"fix": fixes, "other": other, "raw": raw}[m["channel"]]
            writer.add_message(
                channel, log_time=m["log"], data=m["data"], publish_time=m["log"], sequence=m["seq"]
            )
        writer.finish()


def _fix(valid: bool = True) -> bytes:
    record = foxglove.location_fix(1_000_000_000, "vehicle", 48.5, 9.05, 400.0, 1.0)
    if not valid:
        del record["altitude"]  # Foxglove's schema requires it
    return json.dumps(record).encode()


def test_a_clean_file_passes_and_each_fault_is_named(tmp_path: Path) -> None:
    clean = tmp_path / "clean.mcap"
    _write(
        clean,
        [
            {"channel": "fix", "log": 10, "seq": 1, "data": _fix()},
            {"channel": "fix", "log": 20, "seq": 2, "data": _fix()},
            {"channel": "other", "log": 20, "seq": 1, "data": _fix()},
        ],
    )
    faulty = tmp_path / "faulty.mcap"
    _write(
        faulty,
        [
            {"channel": "fix", "log": 20, "seq": 0, "data": _fix()},
            {"channel": "other", "log": 10, "seq": 1, "data": _fix(valid=False)},
            {"channel": "raw", "log": 30, "seq": 1, "data": b"\xfd\x00"},
        ],
        faulty=True,
    )
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(clean.read_bytes()[:-60])
    reports = {Path(r["file"]).name: r for r in second_reader([clean, faulty, cut])}
    assert reports["clean.mcap"]["errors"] == reports["clean.mcap"]["warnings"] == []
    assert reports["clean.mcap"]["complete"]
    assert reports["clean.mcap"]["messages"] == 3
    found = " | ".join(reports["faulty.mcap"]["errors"] + reports["faulty.mcap"]["warnings"])
    for fault in (
        "less than the latest",  # log_time went back: strict order
        "recorded twice",  # one schema, two records
        "sequence 0 after 0",  # the sequence does not count
        "must have required property 'altitude'",  # Foxglove's own schema
        'no "format" in its metadata',  # an encoding no reader knows, undocumented
    ):
        assert fault in found, (fault, found)
    assert not reports["cut.mcap"]["complete"]
    assert any("cut short" in e for e in reports["cut.mcap"]["errors"])
    (allowed,) = second_reader([cut], allow_truncated=True)
    assert allowed["errors"] == []
    assert allowed["messages"] >= 1


def test_the_foxglove_schemas_we_ship_are_foxgloves_own(tmp_path: Path) -> None:
    # A file with every schema the recorder embeds: the reader compares each with
    # @foxglove/schemas' published one, key for key.
    path = tmp_path / "schemas.mcap"
    with open(path, "wb") as stream:
        writer = Writer(stream)
        writer.start(profile="", library="test")
        for file in sorted((SCHEMA_DIR / "foxglove").glob("*.json")):
            schema = writer.register_schema(
                f"foxglove.{file.stem}", "jsonschema", file.read_bytes()
            )
            channel = writer.register_channel(f"/{file.stem}", "json", schema)
            if file.stem == "LocationFix":
                writer.add_message(channel, log_time=1, data=_fix(), publish_time=1, sequence=1)
        writer.finish()
    (report,) = second_reader([path])
    assert (report["errors"], report["warnings"]) == ([], []), report
    assert report["channels"] == 5
