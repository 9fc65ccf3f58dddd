"""Concurrency plumbing for the service: a task group, a drop-oldest queue, the latest-frame
slot, stop signals, a CPU meter, the telemetry under a lock.

``asyncio.TaskGroup`` is 3.11+; the Jetson runs 3.8. :class:`TaskGroup` is
the part of it the service needs: named tasks, the first failure cancels the
rest and is raised from ``async with``, and leaving the block waits for every
task.

The latest-frame slot (:class:`LatestFrameSlot`) sits between a capture thread and the
detector. Policy: keep the latest. A camera produces frames faster than the detector
may take them; a frame the detector has not taken when the next arrives is replaced,
and counted as dropped — the detector always works on the newest picture of the world,
and the count says how much it missed. The capture side never blocks. Policy for a
recording (``lossless``): the capture side waits until the frame before has been taken
— a replay sees every frame, in order.
"""

from __future__ import annotations

import asyncio
import signal
import threading
import time
from collections import deque
from typing import Any, Awaitable, Callable, Deque, Dict, Generic, List, Optional, TypeVar

from onboard.core.clock import ClockEstimate
from onboard.core.telemetry import Telemetry
from onboard.sections import CameraConfig, TelemetryConfig
from onboard.types import Frame, VehicleState

T = TypeVar("T")


class TaskGroup:
    """Named tasks that live and die together (3.8-compatible)."""

    def __init__(self) -> None:
        self._tasks: List[asyncio.Task[Any]] = []
        self._error: Optional[BaseException] = None

    async def __aenter__(self) -> TaskGroup:
        return self

    def create_task(self, coroutine: Awaitable[Any], name: str) -> asyncio.Task[Any]:
        task = asyncio.ensure_future(coroutine)
        task.set_name(name)
        task.add_done_callback(self._on_done)
        self._tasks.append(task)
        return task

    def _on_done(self, task: asyncio.Task[Any]) -> None:
        if task.cancelled() or task.exception() is None:
            return
        if self._error is None:
            self._error = task.exception()
            self.cancel()

    def cancel(self) -> None:
        for task in self._tasks:
            if not task.done():
                task.cancel()

    @property
    def names(self) -> List[str]:
        return [task.get_name() for task in self._tasks]

    async def __aexit__(self, exc_type: Any, exc: Any, tb: Any) -> None:
        if exc_type is not None:
            self.cancel()
        while True:
            pending = [t for t in self._tasks if not t.done()]
            if not pending:
                break
            try:
                await asyncio.wait(pending)
            except asyncio.CancelledError:
                self.cancel()
        if self._error is not None and exc_type is None:
            raise self._error


class DropOldestQueue(Generic[T]):
    """A bounded queue whose ``put`` never blocks: when full, the oldest item is dropped.

    Policy for messages to publishers: the newest state of the world matters
    most, and a stalled consumer must not stall detection; every drop is
    counted (``dropped``) and reported in status.
    """

    def __init__(self, limit: int) -> None:
        self.limit = limit
        self._items: Deque[T] = deque()
        self._ready = asyncio.Event()
        self._taken = asyncio.Event()
        self.dropped = 0
        self.put_count = 0

    def put(self, item: T) -> None:
        if len(self._items) >= self.limit:
            self._items.popleft()
            self.dropped += 1
        self._items.append(item)
        self.put_count += 1
        self._ready.set()

    async def get(self) -> T:
        while not self._items:
            self._ready.clear()
            await self._ready.wait()
        self._taken.set()
        return self._items.popleft()

    async def room(self) -> None:
        """Return once the queue is at most half full: a producer with no deadline (a
        replay) waits here instead of having its messages dropped."""
        while len(self._items) > self.limit // 2:
            self._taken.clear()
            await self._taken.wait()

    def __len__(self) -> int:
        return len(self._items)


class LatestFrameSlot:
    """One frame, overwritten by ``publish`` (any thread), taken by ``next_frame`` (asyncio)
    or ``wait_frame`` (a thread)."""

    def __init__(self, loop: asyncio.AbstractEventLoop, lossless: bool = False) -> None:
        self._loop = loop
        self.lossless = lossless
        self._lock = threading.Condition()
        self._frame: Optional[Frame] = None
        self._closed = False
        self._ready = asyncio.Event()
        self.published = 0
        self.dropped = 0
        self.taken = 0

    def publish(self, frame: Frame) -> None:
        """Put a frame in the slot, replacing (and counting) one not yet taken; ``lossless``:
        waiting until it is taken."""
        with self._lock:
            if self.lossless:
                self._lock.wait_for(lambda: self._frame is None or self._closed)
            if self._closed:
                return
            if self._frame is not None:
                self.dropped += 1
            self._frame = frame
            self.published += 1
            self._lock.notify_all()
        self._loop.call_soon_threadsafe(self._ready.set)

    def close(self, discard: bool = False) -> None:
        """No more frames: a waiting ``next_frame`` returns None once the slot is empty.

        ``discard``: the frame waiting in the slot is dropped (and counted) too — a
        stop, not the end of a source, whose last frame is still to be taken.
        """
        with self._lock:
            self._closed = True
            if discard and self._frame is not None:
                self._frame = None
                self.dropped += 1
            self._lock.notify_all()
        self._loop.call_soon_threadsafe(self._ready.set)

    def wait_frame(self, timeout_s: Optional[float] = None) -> Optional[Frame]:
        """The newest frame not taken yet, blocking this thread until there is one; None
        once closed and empty, or after ``timeout_s``."""
        with self._lock:
            self._lock.wait_for(lambda: self._frame is not None or self._closed, timeout_s)
            frame, self._frame = self._frame, None
            if frame is not None:
                self.taken += 1
                self._lock.notify_all()
            return frame

    def take_nowait(self) -> Optional[Frame]:
        """The newest frame not taken yet, or None at once when there is none."""
        with self._lock:
            frame, self._frame = self._frame, None
            if frame is not None:
                self.taken += 1
                self._lock.notify_all()
            return frame

    async def next_frame(self) -> Optional[Frame]:
        """The newest frame not taken yet, waiting for one; None once closed and empty."""
        while True:
            with self._lock:
                frame, self._frame = self._frame, None
                closed = self._closed
                if frame is not None:
                    self.taken += 1
                    self._lock.notify_all()
                    return frame
                if closed:
                    return None
                self._ready.clear()
            await self._ready.wait()


def install_stop_signals(stop: asyncio.Event) -> Callable[[], None]:
    """SIGINT and SIGTERM set ``stop``; returns the function that restores the old handlers."""
    loop = asyncio.get_event_loop()
    installed: List[int] = []
    for number in (signal.SIGINT, signal.SIGTERM):
        try:
            loop.add_signal_handler(number, stop.set)
            installed.append(number)
        except (NotImplementedError, RuntimeError, ValueError):
            pass  # not the main thread (tests): the caller sets stop itself

    def restore() -> None:
        for number in installed:
            loop.remove_signal_handler(number)

    return restore


class CpuMeter:
    """CPU time per named part of the work, on the threads that do it (thread_time)."""

    def __init__(self) -> None:
        self.cpu_ns: Dict[str, int] = {}

    def add(self, name: str, cpu_ns: int) -> None:
        self.cpu_ns[name] = self.cpu_ns.get(name, 0) + cpu_ns

    def measure(self, name: str, action: Callable[..., T], *args: Any) -> T:
        """``action(*args)``, its CPU time on this thread added to ``name``."""
        started = time.thread_time_ns()
        try:
            return action(*args)
        finally:
            self.add(name, time.thread_time_ns() - started)


class SharedTelemetry(Telemetry):
    """A :class:`~onboard.core.telemetry.Telemetry` that threads may share.

    The event loop feeds it (the link), the detector thread reads the state at each
    exposure and, replaying a log, feeds it too; one re-entrant lock around each call
    keeps a reader from seeing a timeline half-updated.
    """

    def __init__(self, config: TelemetryConfig, camera: CameraConfig) -> None:
        super().__init__(config, camera)
        self._lock = threading.RLock()

    def handle(self, msg_type: str, msg: Any, arrival_local_ns: int) -> int:
        with self._lock:
            return super().handle(msg_type, msg, arrival_local_ns)

    def add_timesync(self, sent_local_ns: int, remote_ns: int, received_local_ns: int) -> bool:
        with self._lock:
            return super().add_timesync(sent_local_ns, remote_ns, received_local_ns)

    def lags(self, t_local_ns: int) -> bool:
        with self._lock:
            return super().lags(t_local_ns)

    def state_at(self, t_local_ns: int) -> VehicleState:
        with self._lock:
            return super().state_at(t_local_ns)

    def clock_estimate(self, now_ns: Optional[int] = None) -> Optional[ClockEstimate]:
        with self._lock:
            return super().clock_estimate(now_ns)
