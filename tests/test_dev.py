"""tools/dev.py: finding the Jetson's Python, and refusing what it does not know."""

from __future__ import annotations

import importlib.util
import sys
from types import ModuleType

import pytest

from tests.helpers import ROOT


def load_dev() -> ModuleType:
    spec = importlib.util.spec_from_file_location("onboard_dev_tool", ROOT / "tools" / "dev.py")
    assert spec is not None
    assert spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


dev = load_dev()


def test_python38_is_found_on_this_machine() -> None:
    python = dev.find_python38()
    assert dev.interpreter_version(python)[:2] == (3, 8)


def test_an_explicit_python38_is_used_first(monkeypatch: pytest.MonkeyPatch) -> None:
    real = dev.find_python38()
    monkeypatch.setenv("ONBOARD_PYTHON38", real)
    monkeypatch.setenv("PATH", "")
    assert dev.find_python38() == real


def test_a_missing_python38_is_named(monkeypatch: pytest.MonkeyPatch) -> None:
    # Nothing on PATH, and the override is an interpreter of another version.
    monkeypatch.setenv("PATH", "")
    if sys.version_info[:2] == (3, 8):
        monkeypatch.setenv("ONBOARD_PYTHON38", "/nonexistent/python3.8")
    else:
        monkeypatch.setenv("ONBOARD_PYTHON38", sys.executable)
    with pytest.raises(dev.DevError) as caught:
        dev.find_python38()
    message = str(caught.value)
    assert "Python 3.8 (the Jetson's interpreter) was not found" in message
    assert "ONBOARD_PYTHON38" in message
    assert "\n" not in message


def test_an_interpreter_that_does_not_run_has_no_version() -> None:
    assert dev.interpreter_version("/nonexistent/python") is None


def test_unknown_commands_are_refused(capsys: pytest.CaptureFixture[str]) -> None:
    assert dev.main(["deploy"]) == 2
    assert "unknown command 'deploy'" in capsys.readouterr().err
