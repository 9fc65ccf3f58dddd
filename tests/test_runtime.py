"""The service's concurrency plumbing: the task group, the drop-oldest queue, stop signals,
and the latest-frame slot (a fast camera thread, a slow consumer, nothing lost silently)."""

from __future__ import annotations

import asyncio
import os
import signal
import threading
import time
from typing import List

import numpy as np
import pytest

from onboard.runtime import (
    CpuMeter,
    DropOldestQueue,
    LatestFrameSlot,
    TaskGroup,
    install_stop_signals,
)
from onboard.types import Frame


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


IMAGE = np.zeros((4, 6, 3), np.uint8)


def _frame(index: int) -> Frame:
    return Frame(index=index, t_local_ns=time.monotonic_ns(), image=IMAGE, source="test")


def test_a_slow_consumer_gets_the_newest_frames_and_the_rest_are_counted() -> None:
    async def scenario() -> List[int]:
        slot = LatestFrameSlot(asyncio.get_running_loop())

        def camera() -> None:
            for index in range(200):
                slot.publish(_frame(index))
                time.sleep(0.0005)
            slot.close()

        thread = threading.Thread(target=camera)
        thread.start()
        seen = []
        while True:
            frame = await slot.next_frame()
            if frame is None:
                break
            seen.append(frame.index)
            await asyncio.sleep(0.01)  # a detector slower than the camera
        thread.join()
        assert slot.published == 200
        assert slot.taken == len(seen)
        assert slot.dropped == slot.published - slot.taken
        return seen

    seen = asyncio.run(scenario())
    assert seen == sorted(set(seen))  # never an older frame after a newer one
    assert seen[-1] == 199  # the last frame is not lost to the close
    assert len(seen) < 200


def test_close_wakes_a_waiting_consumer_and_later_frames_are_ignored() -> None:
    async def scenario() -> None:
        slot = LatestFrameSlot(asyncio.get_running_loop())
        waiter = asyncio.ensure_future(slot.next_frame())
        await asyncio.sleep(0.01)
        assert not waiter.done()
        threading.Thread(target=slot.close).start()
        assert await asyncio.wait_for(waiter, 2.0) is None
        slot.publish(_frame(1))
        assert slot.published == 0
        assert await slot.next_frame() is None

    asyncio.run(scenario())


def test_frames_know_their_size() -> None:
    assert _frame(0).size_wh == (6, 4)


def test_take_nowait_and_a_stop_that_discards_the_waiting_frame() -> None:
    async def main() -> None:
        slot = LatestFrameSlot(asyncio.get_event_loop())
        assert slot.take_nowait() is None
        slot.publish(_frame(0))
        taken = slot.take_nowait()
        assert taken is not None
        assert taken.index == 0
        slot.publish(_frame(1))
        slot.close(discard=True)
        assert await slot.next_frame() is None
        assert (slot.published, slot.taken, slot.dropped) == (2, 1, 1)

    asyncio.run(main())


def test_a_thread_waits_for_frames_and_for_the_close() -> None:
    async def main() -> List[object]:
        slot = LatestFrameSlot(asyncio.get_event_loop())
        got: List[object] = []

        def consumer() -> None:
            while True:
                frame = slot.wait_frame(timeout_s=5.0)
                got.append(None if frame is None else frame.index)
                if frame is None:
                    return

        thread = threading.Thread(target=consumer)
        thread.start()
        slot.publish(_frame(0))
        await asyncio.sleep(0.05)
        slot.close()
        thread.join(timeout=5.0)
        assert slot.wait_frame(timeout_s=0.01) is None
        return got

    assert asyncio.run(main()) == [0, None]
