"""bench threads' settings and its choice among them (the runs themselves are figures)."""

from __future__ import annotations

from tools import bench_threads


def test_every_thread_count_up_to_the_cores_spinning_and_sleeping() -> None:
    assert bench_threads.settings([1, 2]) == [
        (1, 1, True), (1, 1, False),
        (2, 1, True), (2, 1, False), (2, 2, True), (2, 2, False),
    ]  # fmt: skip


def test_the_thriftiest_setting_within_five_percent_of_the_fastest() -> None:
    def row(fps: float, cpu_ms: float) -> dict:
        return {"adaptive_fps": fps, "adaptive_cpu_ms_per_frame": cpu_ms}

    rows = {
        (2, 1, True): row(30.0, 60.0),
        (2, 1, False): row(29.8, 34.0),  # 4 % slower, far less CPU
        (2, 2, True): row(31.0, 64.0),
        (2, 2, False): row(27.0, 33.0),  # 13 % slower: not chosen
        (1, 1, True): row(20.0, 50.0),
    }
    fastest, thrifty = bench_threads.best(rows, 2)
    assert fastest == (2, 2, True)
    assert thrifty == (2, 1, False)
    assert bench_threads.best(rows, 1) == ((1, 1, True), (1, 1, True))
    assert bench_threads.described(thrifty) == "intra_op_threads = 1, spin_wait = false"
