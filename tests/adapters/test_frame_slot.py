"""The latest-frame slot: a fast camera thread, a slow consumer, nothing lost silently."""

from __future__ import annotations

import asyncio
import threading
import time
from typing import List

import numpy as np

from onboard.adapters.frame_slot import LatestFrameSlot
from onboard.types import Frame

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
