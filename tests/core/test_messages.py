"""The messages' encoding: the bytes every sink gets."""

from __future__ import annotations

import json

from onboard.core.messages import encoded


def test_a_message_is_valid_json_whatever_floats_it_holds() -> None:
    data = encoded({"a": float("nan"), "b": [1.5, float("inf")], "c": {"d": -float("inf")}})
    assert json.loads(data) == {"a": None, "b": [1.5, None], "c": {"d": None}}
    assert b"NaN" not in data
    assert encoded({"x": 1.25, "y": "z"}) == b'{"x":1.25,"y":"z"}'
