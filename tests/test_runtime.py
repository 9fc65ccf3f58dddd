"""The service's concurrency plumbing: the task group, the drop-oldest queue, stop signals."""

from __future__ import annotations

import asyncio
import os
import signal
from typing import List

import pytest

from onboard.runtime import CpuMeter, DropOldestQueue, TaskGroup, install_stop_signals


def test_the_first_failure_cancels_the_others_and_is_raised() -> None:
    cancelled: List[str] = []

    async def forever(name: str) -> None:
        try:
            await asyncio.sleep(3600)
        except asyncio.CancelledError:
            cancelled.append(name)
            raise

    async def fails() -> None:
        await asyncio.sleep(0.01)
        raise RuntimeError("camera thread died")

    async def main() -> List[str]:
        async with TaskGroup() as group:
            group.create_task(forever("status"), "status")
            group.create_task(forever("publishing"), "publishing")
            group.create_task(fails(), "capture")
            names = group.names
        return names

    with pytest.raises(RuntimeError, match="camera thread died"):
        asyncio.run(main())
    assert sorted(cancelled) == ["publishing", "status"]


def test_leaving_the_group_waits_for_every_task() -> None:
    finished: List[str] = []

    async def work(name: str, delay_s: float) -> None:
        await asyncio.sleep(delay_s)
        finished.append(name)

    async def main() -> List[str]:
        async with TaskGroup() as group:
            group.create_task(work("slow", 0.05), "slow")
            group.create_task(work("fast", 0.0), "fast")
            return group.names

    assert asyncio.run(main()) == ["slow", "fast"]
    assert finished == ["fast", "slow"]


def test_the_queue_drops_the_oldest_and_counts_it() -> None:
    async def main() -> List[int]:
        queue: DropOldestQueue[int] = DropOldestQueue(3)
        for item in range(5):
            queue.put(item)
        assert (queue.dropped, queue.put_count, len(queue)) == (2, 5, 3)
        return [await queue.get() for _ in range(3)]

    assert asyncio.run(main()) == [2, 3, 4]


def test_a_waiting_get_wakes_on_put() -> None:
    async def main() -> str:
        queue: DropOldestQueue[str] = DropOldestQueue(1)
        waiter = asyncio.ensure_future(queue.get())
        await asyncio.sleep(0.01)
        assert not waiter.done()
        queue.put("status")
        return await asyncio.wait_for(waiter, 1.0)

    assert asyncio.run(main()) == "status"


@pytest.mark.parametrize("which", [signal.SIGTERM, signal.SIGINT])
def test_stop_signals_set_the_event_and_are_restored(which: int) -> None:
    before = signal.getsignal(which)

    async def main() -> bool:
        stop = asyncio.Event()
        restore = install_stop_signals(stop)
        os.kill(os.getpid(), which)
        await asyncio.wait_for(stop.wait(), 2.0)
        restore()
        return stop.is_set()

    assert asyncio.run(main())
    assert signal.getsignal(which) == before


def test_cpu_meter_adds_the_time_of_each_part() -> None:
    meter = CpuMeter()
    total = meter.measure("detection", lambda: sum(i * i for i in range(200_000)))
    assert total > 0
    meter.add("detection", 5)
    assert meter.cpu_ns["detection"] > 5
