"""Concurrency plumbing for the service: a task group, a drop-oldest queue, stop signals.

``asyncio.TaskGroup`` is 3.11+; the Jetson runs 3.8. :class:`TaskGroup` is
the part of it the service needs: named tasks, the first failure cancels the
rest and is raised from ``async with``, and leaving the block waits for every
task.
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
from onboard.types import VehicleState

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
        return self._items.popleft()

    def __len__(self) -> int:
        return len(self._items)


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
