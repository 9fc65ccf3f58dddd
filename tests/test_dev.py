"""tools/dev.py: finding the Jetson's Python, and refusing what it does not know."""

from __future__ import annotations

import importlib.util
import subprocess
import sys
from pathlib import Path
from types import ModuleType
from typing import Any, List, Sequence, Tuple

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


def test_environments_are_made_with_the_interpreter_below_a_venv() -> None:
    """Run from .venv's own interpreter (as the tests are), dev.py builds environments
    with the interpreter .venv was made from: refreshing .venv with its own would
    delete it first."""
    python = dev.base_python()
    assert Path(python).exists()
    if sys.prefix != sys.base_prefix:
        assert Path(sys.prefix) not in Path(python).parents
    assert dev.interpreter_version(python)[:2] == sys.version_info[:2]


def test_an_interpreter_that_does_not_run_has_no_version() -> None:
    assert dev.interpreter_version("/nonexistent/python") is None


def test_unknown_commands_are_refused(capsys: pytest.CaptureFixture[str]) -> None:
    assert dev.main(["deploy"]) == 2
    assert "unknown command 'deploy'" in capsys.readouterr().err


def test_the_service_environment_has_no_training_stack_and_the_check_adds_it(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    installs: List[List[str]] = []

    def fake_run(argv: Sequence[str], **_: object) -> Any:
        if list(argv[1:3]) == ["-m", "venv"]:
            Path(argv[3]).mkdir(parents=True)
        return subprocess.CompletedProcess(list(argv), 0)

    monkeypatch.setattr(dev, "pip_install", lambda venv, extras: installs.append(list(extras)))
    monkeypatch.setattr(dev, "interpreter_version", lambda python: (3, 11, 7))
    monkeypatch.setattr(dev.subprocess, "run", fake_run)
    venv = tmp_path / "venv"
    dev.ensure_venv(venv, "python3")  # what `dev.py onboard` asks for
    dev.ensure_venv(venv, "python3")  # reused as it is
    assert installs == [[]]
    dev.ensure_venv(venv, "python3", dev.CHECK_EXTRAS)  # `dev.py check`: the extras added
    dev.ensure_venv(venv, "python3")  # more than asked for serves
    assert installs == [[], ["dev", "train"]]


def test_dev_onboard_asks_for_the_service_dependencies_only(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    asked: List[Tuple[object, ...]] = []

    def ensure_venv(*args: object) -> Path:
        asked.append(args)
        return Path("python")

    monkeypatch.setattr(dev, "ensure_venv", ensure_venv)
    monkeypatch.setattr(dev.os, "execv", lambda *args: None)
    dev.cmd_onboard(["sim"])
    assert asked == [(dev.DEFAULT_VENV, dev.base_python())]


def test_the_long_steps_run_side_by_side_each_output_whole_and_in_order(
    tmp_path: Path, capfd: pytest.CaptureFixture[str]
) -> None:
    """Real processes, two at once: the first waits for a file the second writes (one by
    one it would give up); its lines come together, after the second's, which ended first;
    results in the steps' order, a failure reported as such."""
    flag = tmp_path / "flag"
    first = (
        "import pathlib, sys, time\n"
        f"flag = pathlib.Path({str(flag)!r})\n"
        "print('first 0', flush=True)\n"
        "deadline = time.monotonic() + 60\n"
        "while not flag.exists() and time.monotonic() < deadline:\n"
        "    time.sleep(0.05)\n"
        "time.sleep(1.5)\n"
        "print('first 1', flush=True)\n"
        "sys.exit(0 if flag.exists() else 1)\n"
    )
    second = f"import pathlib; pathlib.Path({str(flag)!r}).touch(); print('second'); exit(3)"
    steps = [
        ("first", [sys.executable, "-c", first]),
        ("second", [sys.executable, "-c", second]),
        ("third", [sys.executable, "-c", "print('third')"]),
    ]
    results = dev.run_steps_at_once(steps, 2)
    assert [(name, ok) for name, ok, _ in results] == [
        ("first", True),
        ("second", False),
        ("third", True),
    ]
    out = capfd.readouterr().out
    blocks = {block.split(":", 1)[0]: block for block in out.split("\n=== ")[1:]}
    assert set(blocks) == {"first", "second", "third"}
    assert "first 0\nfirst 1\n" in blocks["first"]
    assert "second" in blocks["second"].split("\n", 1)[1]
    assert "first" not in blocks["second"].split("\n", 1)[1]
    assert out.index("=== second") < out.index("=== first")


@pytest.mark.parametrize("text", ["0", "two", "-1"])
def test_a_bad_number_of_check_jobs_is_one_line(text: str, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("ONBOARD_CHECK_JOBS", text)
    with pytest.raises(dev.DevError) as caught:
        dev.check_jobs()
    assert "ONBOARD_CHECK_JOBS" in str(caught.value)
    assert "\n" not in str(caught.value)


def test_check_jobs_default_to_two_on_two_cores(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("ONBOARD_CHECK_JOBS", raising=False)
    monkeypatch.setattr(dev.os, "cpu_count", lambda: 2)
    assert dev.check_jobs() == 2
    monkeypatch.setattr(dev.os, "cpu_count", lambda: 1)
    assert dev.check_jobs() == 1
    monkeypatch.setenv("ONBOARD_CHECK_JOBS", "1")
    monkeypatch.setattr(dev.os, "cpu_count", lambda: 2)
    assert dev.check_jobs() == 1


def test_cpu_load_keeps_busy_processes_running_and_stops_them() -> None:
    with dev.CpuLoad(per_core=1) as load:
        assert len(load.processes) == dev.cores_of_this_machine()
        assert all(p.poll() is None for p in load.processes)  # spinning
    assert all(p.poll() is not None for p in load.processes)  # stopped, and reaped
    assert dev.CpuLoad(per_core=0).count == 0


def test_check_takes_under_load_and_nothing_else(capsys: pytest.CaptureFixture[str]) -> None:
    assert dev.main(["check", "--under-load", "--extra"]) == 2
    assert "unknown command" in capsys.readouterr().err
