"""bench service's windows: the schedule of one run, and which frames the camera offers."""

from __future__ import annotations

from tools import bench_service


def test_the_windows_alternate_after_the_lead_and_the_camera_keeps_to_the_service_ones() -> None:
    # The bare inference works on its pair's frames: A B A B, its window after theirs.
    windows = bench_service.Windows(pairs=2, window_s=1.5, bare_b=True)
    assert windows.spans() == [
        (0, "a", 2.0, 3.5),
        (0, "b", 3.5, 5.0),
        (1, "a", 5.0, 6.5),
        (1, "b", 6.5, 8.0),
    ]
    assert windows.seconds == 8.0
    # The lead and the service's windows have frames; the bare inference's have none.
    assert [windows.offered(t) for t in (0.0, 1.9, 2.0, 3.4, 3.5, 4.9, 5.0, 6.4, 6.5)] == [
        True, True, True, True, False, False, True, True, False,
    ]  # fmt: skip
    # A sink on and off (the video, the recorder): A B B A, the camera offering throughout.
    sink = bench_service.Windows(2, 1.5)
    assert [c for _, c, _, _ in sink.spans()] == ["a", "b", "b", "a"]
    assert all(sink.offered(t) for t in (0.0, 4.0, 7.9))
    figures = bench_service.window_figures(
        [
            {"pair": 0, "condition": "a", "frames": 18, "wall_s": 2.0, "cpu_s": 0.9},
            {"pair": 0, "condition": "b", "frames": 20, "wall_s": 2.0, "cpu_s": 0.8},
            {"pair": 1, "condition": "b", "frames": 20, "wall_s": 2.0, "cpu_s": 0.8},
            {"pair": 1, "condition": "a", "frames": 19, "wall_s": 2.0, "cpu_s": 0.95},
        ]
    )
    assert figures["service_over_bare"].median == (18 / 20 + 19 / 20) / 2
    assert figures["cpu_ms_service"].median == 50.0
    assert figures["cpu_ms_bare"].median == 40.0
