"""systemd's notify protocol, for real: READY=1, WATCHDOG=1, STATUS= and STOPPING=1 as
datagrams on an AF_UNIX socket the test binds, from `onboard sim` run as a user (or
systemd) starts it; and a detector that hangs for real (an ONNX Loop that runs for hours
on a real frame) stops the watchdog's pings, and systemd's rule restarts the service.

systemd itself does not run here (no service manager is PID 1 in this container): the
test plays its part, as sd_notify(3) and systemd.service(5) describe it — the socket,
$WATCHDOG_USEC, SIGABRT when the watchdog is not fed in time, Restart=on-failure.
"""

from __future__ import annotations

import ctypes
import os
import signal
import socket
import subprocess
import sys
import time
import uuid
from pathlib import Path
from typing import Any, Callable, Dict, List, Optional, Tuple

import numpy as np

from onboard.adapters.systemd_notify import SystemdNotify, socket_address
from onboard.core.readiness import liveness, warm_up_text
from onboard.sections import ServiceConfig
from tests.adapters.harness import free_udp_port
from tests.adapters.onnx_models import hanging_detector, onboard_metadata, yolov8_candidates
from tests.adapters.test_zenoh_bus import free_endpoint
from tests.helpers import ROOT

PR_SET_MDWE, PR_GET_MDWE, PR_MDWE_REFUSE_EXEC_GAIN = 65, 66, 1


def status(link: str = "ok", busy_s: Optional[float] = None, **more: Any) -> Dict[str, Any]:
    return {
        "state": "running",
        "health": "ok",
        "fps": 9.5,
        "problems": [],
        "link": {"state": link},
        "detector": {"busy_s": busy_s},
        **more,
    }


# -- the decision (pure) ---------------------------------------------------------------------


def test_ready_once_the_link_locks_or_after_the_wait_without_it() -> None:
    waiting = liveness(status("waiting"), 5.0, 60.0, 10.0, False)
    assert not waiting.ready
    assert waiting.alive
    assert waiting.text == "waiting for the autopilot (link waiting, 5 of 60 s)"
    locked = liveness(status("ok"), 5.0, 60.0, 10.0, False)
    assert locked.ready
    assert locked.ready_without_link == ""
    assert locked.text == "ok, 9.5 fps"
    late = liveness(status("lost"), 61.0, 60.0, 10.0, False)
    assert late.ready
    assert late.ready_without_link == "no autopilot link (lost) after 60 s"
    # Once ready, a link lost later does not take it back (systemd has no "unready").
    assert liveness(status("lost"), 1.0, 60.0, 10.0, True).ready


def test_a_frame_held_past_the_stall_limit_withholds_the_ping() -> None:
    busy = liveness(status(busy_s=0.2), 5.0, 60.0, 10.0, True)
    assert busy.alive
    stalled = liveness(status(busy_s=12.4), 5.0, 60.0, 10.0, True)
    assert not stalled.alive
    assert stalled.text == "detector stalled: one frame for 12 s (limit 10 s)"


def test_the_status_line_says_health_and_problems() -> None:
    degraded = status(health="degraded", problems=["autopilot link lost", "3 frames failed"])
    line = liveness(degraded, 5.0, 60.0, 10.0, True).text
    assert line == "degraded, 9.5 fps: autopilot link lost; 3 frames failed"
    assert liveness(status(state="stopping"), 5.0, 60.0, 10.0, True).text == "stopping"
    assert warm_up_text(3, 13) == "warming up the models: 3/13 input shapes"


# -- the adapter on a real socket --------------------------------------------------------------


def bound(name: str) -> socket.socket:
    listener = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    listener.bind(socket_address(name))
    listener.settimeout(5.0)
    return listener


def test_notifications_reach_a_real_socket_file_and_abstract(tmp_path: Path) -> None:
    for name in (str(tmp_path / "notify"), f"@onboard-test-{uuid.uuid4().hex}"):
        listener = bound(name)
        notify = SystemdNotify(ServiceConfig(), {"NOTIFY_SOCKET": name, "WATCHDOG_USEC": "3000000"})
        assert notify.watchdog_s == 3.0
        assert notify.status_name == "systemd"
        notify.warm_up_progress(1, 2)
        assert (
            listener.recv(4096) == b"STATUS=warming up the models: 1/2 input shapes\nWATCHDOG=1\n"
        )
        notify.put("status", status(), b"")
        assert listener.recv(4096) == b"READY=1\nWATCHDOG=1\nSTATUS=ok, 9.5 fps\n"
        notify.put("detections", {}, b"")  # only the status message speaks
        notify.put("status", status(busy_s=30.0), b"")
        assert listener.recv(4096) == b"STATUS=detector stalled: one frame for 30 s (limit 10 s)\n"
        assert (notify.pings, notify.pings_withheld, notify.failed) == (1, 1, 0)
        listener.close()


def test_no_socket_no_words_and_a_dead_socket_counted_not_raised(tmp_path: Path) -> None:
    quiet = SystemdNotify(ServiceConfig(), {})
    quiet.put("status", status(), b"")
    assert (quiet.enabled, quiet.sent, quiet.status_name) == (False, 0, None)
    # A watchdog set for another process (WATCHDOG_PID) is not ours to feed.
    other = SystemdNotify(
        ServiceConfig(), {"NOTIFY_SOCKET": "@x", "WATCHDOG_USEC": "1000000", "WATCHDOG_PID": "1"}
    )
    assert other.watchdog_s is None
    gone = SystemdNotify(ServiceConfig(), {"NOTIFY_SOCKET": str(tmp_path / "nobody")})
    gone.put("status", status(), b"")
    gone.put("status", status(), b"")
    assert gone.failed == 2
    assert gone.sent == 0
    assert "nobody" in gone.status()["last_error"]


# -- onboard sim under the protocol --------------------------------------------------------------


def mdwe_supported() -> bool:
    """Whether this kernel has PR_SET_MDWE (6.3 and newer): what systemd's
    MemoryDenyWriteExecute=yes enforces, with seccomp, on the unit."""
    libc = ctypes.CDLL(None, use_errno=True)
    return bool(libc.prctl(PR_GET_MDWE, 0, 0, 0, 0) >= 0)


def deny_write_execute() -> None:
    """In the child, before exec: no memory both writable and executable, ever (kept
    across exec)."""
    libc = ctypes.CDLL(None, use_errno=True)
    if libc.prctl(PR_SET_MDWE, PR_MDWE_REFUSE_EXEC_GAIN, 0, 0, 0) != 0:
        raise OSError(ctypes.get_errno(), "PR_SET_MDWE")


class Manager:
    """systemd's side of one Type=notify service with WatchdogSec: it starts the command
    with $NOTIFY_SOCKET and $WATCHDOG_USEC, reads every notification, and, as systemd
    does, sends SIGABRT when the watchdog goes unfed and restarts on failure."""

    def __init__(self, argv: List[str], watchdog_s: float, **popen: Any) -> None:
        self.name = f"@onboard-test-{uuid.uuid4().hex}"
        self.listener = bound(self.name)
        self.listener.settimeout(0.2)
        self.argv, self.watchdog_s, self.popen = argv, watchdog_s, popen
        self.heard: List[Tuple[float, int, Dict[str, str]]] = []  # (time, start, fields)
        self.starts = 0
        self.process: Optional[subprocess.Popen] = None

    def start(self) -> subprocess.Popen:
        env = {
            **os.environ,
            "NOTIFY_SOCKET": self.name,
            "WATCHDOG_USEC": str(int(self.watchdog_s * 1e6)),
            "PYTHONUNBUFFERED": "1",
        }
        self.starts += 1
        self.process = subprocess.Popen(
            self.argv,
            env=env,
            cwd=str(ROOT),
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            text=True,
            **self.popen,
        )
        return self.process

    def listen(self, until: Callable[[], bool], timeout_s: float) -> None:
        """Notifications until ``until()`` or the timeout (a test failure)."""
        deadline = time.monotonic() + timeout_s
        while not until():
            assert time.monotonic() < deadline, f"timed out; heard {self.heard[-5:]}"
            try:
                data = self.listener.recv(65536)
            except socket.timeout:
                continue
            fields = dict(line.split("=", 1) for line in data.decode().splitlines() if "=" in line)
            self.heard.append((time.monotonic(), self.starts, fields))

    def of_start(self, start: int) -> List[Dict[str, str]]:
        return [fields for _, n, fields in self.heard if n == start]

    def ready(self, start: int) -> bool:
        return any(f.get("READY") == "1" for f in self.of_start(start))

    def last_ping_s(self) -> float:
        pings = [t for t, n, f in self.heard if n == self.starts and "WATCHDOG" in f]
        return time.monotonic() - (pings[-1] if pings else 0.0)

    def close(self) -> None:
        if self.process is not None and self.process.poll() is None:
            self.process.kill()
            self.process.wait()
        self.listener.close()


def sim_argv(toml: Path) -> List[str]:
    return [sys.executable, "-m", "onboard", "sim", "--config", str(toml), "--duration", "120"]


def sim_toml(folder: Path, extra: str = "") -> Path:
    toml = folder / "onboard.toml"
    toml.write_text(
        f'[telemetry]\nconnection = "udpin:127.0.0.1:{free_udp_port()}"\n'
        f'[zenoh]\nvehicle_id = "uav-3"\nlisten = ["{free_endpoint()}"]\n'
        "[recorder]\nenabled = false\n" + extra
    )
    return toml


def test_sim_warms_up_says_ready_feeds_the_watchdog_and_stops(tmp_path: Path) -> None:
    # Under the kernel's MemoryDenyWriteExecute where it has one: the unit sets
    # MemoryDenyWriteExecute=yes, and this is the proof that the CPU path (Python, numpy,
    # onnxruntime, OpenCV, Zenoh, pymavlink) never needs writable executable memory.
    mdwe = {"preexec_fn": deny_write_execute} if mdwe_supported() else {}
    manager = Manager(sim_argv(sim_toml(tmp_path)), watchdog_s=5.0, **mdwe)
    try:
        process = manager.start()
        manager.listen(lambda: manager.ready(1), 150)
        manager.listen(lambda: sum("WATCHDOG" in f for f in manager.of_start(1)) >= 20, 60)
        process.send_signal(signal.SIGTERM)
        manager.listen(lambda: process.poll() is not None, 30)
        manager.listen(lambda: any("STOPPING" in f for f in manager.of_start(1)), 5)
        assert process.returncode == 0, process.stderr.read() if process.stderr else ""
    finally:
        manager.close()
    heard = manager.of_start(1)
    ready_at = next(i for i, f in enumerate(heard) if f.get("READY") == "1")
    warming = [f["STATUS"] for f in heard[:ready_at] if f.get("STATUS", "").startswith("warming")]
    total = int(warming[-1].split("/")[1].split()[0])
    # Every input shape of both experts ran, each one said, before READY=1.
    assert warming == [warm_up_text(i, total) for i in range(1, total + 1)]
    assert total >= 2
    after = heard[ready_at:]
    assert all(f["STATUS"].startswith(("ok", "degraded", "stopping")) for f in after)
    stopping = next(i for i, f in enumerate(after) if "STOPPING" in f)
    assert after[stopping]["STATUS"] == "stopping"
    # Fed at the status rate (1 Hz) while running: never a gap near WatchdogSec.
    pings = [t for t, n, f in manager.heard if n == 1 and "WATCHDOG" in f]
    assert max(np.diff(pings)) < manager.watchdog_s / 2


def test_a_hung_detector_stops_the_pings_and_systemd_restarts_it(tmp_path: Path) -> None:
    model = hanging_detector(
        tmp_path / "hang.onnx",
        yolov8_candidates([[320, 240, 40, 40]], [[0.9]]),
        onboard_metadata("yolov8", ["car"]),
    )
    toml = sim_toml(
        tmp_path,
        f'[experts]\nbev_model = "{model}"\nbaseline_model = "{model}"\n'
        "[service]\ndetector_stall_s = 2\n",
    )
    manager = Manager(sim_argv(toml), watchdog_s=4.0)
    try:
        first = manager.start()
        manager.listen(lambda: manager.ready(1), 120)
        # The first real frame hangs the detector: the status says so, the pings stop.
        manager.listen(
            lambda: any("stalled" in f.get("STATUS", "") for f in manager.of_start(1)), 60
        )
        manager.listen(lambda: manager.last_ping_s() > manager.watchdog_s, 30)
        assert first.poll() is None  # alive, and hung: what only a watchdog can see
        first.send_signal(signal.SIGABRT)  # systemd's WatchdogSignal
        first.wait(30)
        assert first.returncode == -signal.SIGABRT
        # Restart=on-failure: a start of its own, warm and ready again.
        second = manager.start()
        manager.listen(lambda: manager.ready(2), 120)
        manager.listen(
            lambda: any("stalled" in f.get("STATUS", "") for f in manager.of_start(2)), 60
        )
        # Stopped while hung, it gives the frame up after detector_stall_s and fails
        # (exit 1: on-failure again), with the reason in one line.
        second.send_signal(signal.SIGTERM)
        second.wait(30)
        errors = second.stderr.read() if second.stderr else ""
    finally:
        manager.close()
    assert second.returncode == 1, errors
    assert "onboard sim: the detector hung: its frame was abandoned after 2 s" in errors
    assert "Traceback" not in errors
    withheld = [f for f in manager.of_start(1) if "stalled" in f.get("STATUS", "")]
    assert withheld
    assert all("WATCHDOG" not in f for f in withheld)


def test_a_manager_that_stops_reading_never_blocks_the_service() -> None:
    # Found by bench soak: a blocking send to a full socket stalled the event loop, and
    # the frames piled up behind it (14 MB/s).
    name = f"@onboard-test-{uuid.uuid4().hex}"
    listener = bound(name)  # bound, never read
    notify = SystemdNotify(ServiceConfig(), {"NOTIFY_SOCKET": name})
    for _ in range(5000):
        notify.put("status", status(), b"")
    listener.close()
    assert notify.failed > 0
    assert notify.sent + notify.failed == 5000
    assert "Resource temporarily unavailable" in notify.last_error
