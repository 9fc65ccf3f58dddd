"""The messages: their encoding (the bytes every sink gets), and their TypedDicts held to
the JSON Schema files we ship."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Dict, List, Optional, get_type_hints

import pytest

from onboard.core import messages
from onboard.core.messages import encoded


def test_a_message_is_valid_json_whatever_floats_it_holds() -> None:
    data = encoded({"a": float("nan"), "b": [1.5, float("inf")], "c": {"d": -float("inf")}})
    assert json.loads(data) == {"a": None, "b": [1.5, None], "c": {"d": None}}
    assert b"NaN" not in data
    assert encoded({"x": 1.25, "y": "z"}) == b'{"x":1.25,"y":"z"}'


# -- the TypedDicts are the schemas --------------------------------------------------------

SCHEMA_DIR = Path(messages.__file__).resolve().parent.parent / "schemas"
#: The status's parts each sink adds under its own name (its status()), not typed here.
SINK_PARTS = {"recorder", "mavlink_out", "cot", "video_out", "systemd", "zenoh"}


def _object(node: Dict[str, Any]) -> Dict[str, Any]:
    """The object a schema node describes: itself, an array's items, a nullable's object."""
    if node.get("type") == "array":
        return _object(node["items"])
    for choice in node.get("oneOf", node.get("anyOf", [])):
        if choice.get("type") == "object" or "properties" in choice:
            return _object(choice)
    additional = node.get("additionalProperties")
    if "properties" not in node and isinstance(additional, dict):
        return _object(additional)  # a map of records (info's models)
    return node


def _typed_dict(annotation: Any) -> Optional[Any]:
    """The TypedDict an annotation holds (itself, a list's, an optional's, a map's)."""
    if (
        isinstance(annotation, type)
        and issubclass(annotation, dict)
        and hasattr(annotation, "__annotations__")
    ):
        return annotation
    for argument in getattr(annotation, "__args__", ()) or ():
        found = _typed_dict(argument)
        if found is not None:
            return found
    return None


def _mismatches(typed: Any, node: Dict[str, Any], where: str) -> List[str]:
    """Keys the TypedDict and the schema's object do not share, and so on down."""
    properties = _object(node).get("properties", {})
    hints = get_type_hints(typed)
    keys = set(hints) - (SINK_PARTS if typed is messages.StatusMessage else set())
    schema_keys = set(properties) - (SINK_PARTS if typed is messages.StatusMessage else set())
    problems = [f"{where}: {sorted(keys ^ schema_keys)}"] if keys != schema_keys else []
    for key in sorted(keys & schema_keys):
        inner = _typed_dict(hints[key])
        if inner is not None:
            problems += _mismatches(inner, properties[key], f"{where}.{key}")
    return problems


@pytest.mark.parametrize(
    ("topic", "typed"),
    [
        ("detections", messages.DetectionsMessage),
        ("tracks", messages.TracksMessage),
        ("telemetry", messages.TelemetryMessage),
        ("status", messages.StatusMessage),
        ("info", messages.InfoMessage),
    ],
)
def test_each_message_has_the_keys_of_its_schema_all_the_way_down(topic: str, typed: Any) -> None:
    schema = json.loads((SCHEMA_DIR / f"{topic}.schema.json").read_text(encoding="utf-8"))
    assert _mismatches(typed, schema, topic) == []
    assert messages.SCHEMAS[topic] == schema["properties"]["schema"].get(
        "const", messages.SCHEMAS[topic]
    )


def test_an_image_message_is_valid_against_its_schema_and_carries_the_jpeg() -> None:
    import base64

    import jsonschema

    schema = json.loads((SCHEMA_DIR / "image.schema.json").read_text(encoding="utf-8"))
    jpeg = b"\xff\xd8\xff\xe0 not really a picture \xff\xd9"
    message = messages.image_message("uav-3", 17, 123_456_789, jpeg, 0.5, (640, 360))
    jsonschema.Draft202012Validator(schema).validate(message)
    assert message["schema"] == messages.IMAGE == schema["properties"]["schema"]["const"]
    assert base64.b64decode(message["data"]) == jpeg
    assert (message["frame_index"], message["scale"], message["width_px"]) == (17, 0.5, 640)
