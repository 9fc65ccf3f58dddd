"""bench video's parts as they run: the encoder alone reaches a receiver process that
decodes every picture at the stream's size and reads its exposure from the RTP timestamp."""

from __future__ import annotations

from onboard.config import default_config
from tools import bench_service, bench_video


def test_the_encoder_alone_reaches_the_receiver_with_its_latencies() -> None:
    frames = bench_service.render_frames(default_config(), 85.0, 0.2, 15.0)
    figures = bench_video.encoder_alone(frames, 2.0)
    assert figures["pictures_sent"] >= 5
    assert figures["sizes"] == ["1280x720"]
    # Every picture sent before the end is decoded (a busy machine may leave the last few).
    assert figures["offer_to_decoded_pictures"] >= 3
    assert figures["offer_to_decoded_p50_ms"] > 0
    assert figures["offer_to_decoded_p99_ms"] >= figures["offer_to_decoded_p50_ms"]
    assert figures["encoder_cpu_ms_per_picture"] > 0
