"""The MAVLink camera protocol as QGroundControl speaks it: requests, tracking, intervals."""

from __future__ import annotations

import dataclasses
import math
from typing import Any, Dict, List

from onboard.config import CameraConfig, MavlinkCameraConfig
from onboard.core import camera_protocol as cp
from onboard.core.targets import FrameContext, TargetsState, on_tracks, select, set_interval
from onboard.sections import TargetsConfig, VideoOutConfig

CAMERA = cp.identity_of(
    MavlinkCameraConfig(stream="rtp-udp", stream_uri="5600"), CameraConfig(), "1.2.3"
)
assert CAMERA is not None
CONTEXT = FrameContext(7, 1000, 500)
#: Two tracks seen in frame 7: a car on the left, a person on the right.
TRACKS: List[Dict[str, Any]] = [
    {"track_id": 3, "seen": True, "box_xyxy": [100.0, 100.0, 200.0, 150.0]},
    {"track_id": 5, "seen": True, "box_xyxy": [700.0, 300.0, 740.0, 380.0]},
    {"track_id": 9, "seen": False, "box_xyxy": None},
]


def command(number: int, *params: float) -> cp.Command:
    padded = (tuple(params) + (0.0,) * 7)[:7]
    return cp.Command(255, 190, number, padded)  # type: ignore[arg-type]


def fields(message: Any) -> Dict[str, Any]:
    return message.as_kwargs()


def test_the_heartbeat_says_camera_as_ground_stations_look_for_it() -> None:
    beat = fields(cp.heartbeat())
    assert beat["type"] == 30
    assert beat["autopilot"] == 8


def test_camera_information_by_request_message_and_by_the_legacy_command() -> None:
    assert CAMERA is not None
    for asked in (
        command(cp.MAV_CMD_REQUEST_MESSAGE, cp.CAMERA_INFORMATION),
        command(cp.MAV_CMD_REQUEST_CAMERA_INFORMATION, 1),
    ):
        answer = cp.answer(asked, CAMERA, 1234)
        assert answer.result == cp.ACCEPTED
        ack, info = answer.messages
        assert ack.name == "command_ack"
        assert fields(ack)["command"] == asked.command
        assert (fields(ack)["target_system"], fields(ack)["target_component"]) == (255, 190)
        values = fields(info)
        assert info.name == "camera_information"
        assert bytes(values["model_name"]).rstrip(b"\0") == b"onboard"
        assert len(values["vendor_name"]) == 32
        assert values["resolution_h"] == 1280
        assert values["focal_length"] == 4.5
        assert values["time_boot_ms"] == 1234
        flags = values["flags"]
        assert flags & cp.CAMERA_CAP_FLAGS_HAS_TRACKING_RECTANGLE
        assert flags & cp.CAMERA_CAP_FLAGS_HAS_TRACKING_POINT
        assert flags & cp.CAMERA_CAP_FLAGS_HAS_VIDEO_STREAM
        # As QGroundControl decodes it: 1.2.3.
        assert values["firmware_version"] == (1 << 24) | (2 << 16) | 3


def test_the_video_stream_by_its_id_or_all_and_none_where_there_is_none() -> None:
    assert CAMERA is not None
    for asked in (
        command(cp.MAV_CMD_REQUEST_MESSAGE, cp.VIDEO_STREAM_INFORMATION, 0),
        command(cp.MAV_CMD_REQUEST_MESSAGE, cp.VIDEO_STREAM_INFORMATION, 1),
        command(cp.MAV_CMD_REQUEST_VIDEO_STREAM_INFORMATION, 1),
    ):
        answer = cp.answer(asked, CAMERA, 0)
        assert answer.result == cp.ACCEPTED
        stream = fields(answer.messages[1])
        # RTP over UDP as a bare port: what QGroundControl 4.0 to 5.0 all read.
        assert (stream["type"], stream["uri"], stream["count"]) == (1, b"5600", 1)
        assert stream["encoding"] == 1
        assert stream["resolution_v"] == 720
        assert 60 < stream["hfov"] < 70  # a 6.17 mm sensor behind 4.5 mm
    stream_two = command(cp.MAV_CMD_REQUEST_MESSAGE, cp.VIDEO_STREAM_INFORMATION, 2)
    assert cp.answer(stream_two, CAMERA, 0).result == cp.DENIED
    no_video = dataclasses.replace(CAMERA, stream=None)
    assert not no_video.flags & cp.CAMERA_CAP_FLAGS_HAS_VIDEO_STREAM
    stream_one = command(cp.MAV_CMD_REQUEST_MESSAGE, cp.VIDEO_STREAM_INFORMATION, 1)
    assert cp.answer(stream_one, no_video, 0).result == cp.DENIED


def test_settings_capture_status_and_storage_answer_what_qgroundcontrol_asks_next() -> None:
    assert CAMERA is not None
    for message_id, name in (
        (cp.CAMERA_SETTINGS, "camera_settings"),
        (cp.CAMERA_CAPTURE_STATUS, "camera_capture_status"),
        (cp.STORAGE_INFORMATION, "storage_information"),
        (cp.VIDEO_STREAM_STATUS, "video_stream_status"),
    ):
        answer = cp.answer(command(cp.MAV_CMD_REQUEST_MESSAGE, message_id, 0), CAMERA, 0)
        assert answer.result == cp.ACCEPTED
        assert answer.messages[1].name == name
    storage = cp.answer(command(cp.MAV_CMD_REQUEST_STORAGE_INFORMATION, 0, 1), CAMERA, 0)
    assert storage.result == cp.ACCEPTED  # param1 is the storage id there, 0: all
    assert fields(storage.messages[1])["status"] == cp.STORAGE_STATUS_NOT_SUPPORTED


def test_what_the_camera_has_not_or_cannot_parse_is_refused_in_its_ack() -> None:
    assert CAMERA is not None
    refused = {
        command(cp.MAV_CMD_REQUEST_MESSAGE, 33): cp.UNSUPPORTED,  # GLOBAL_POSITION_INT
        command(cp.MAV_CMD_REQUEST_MESSAGE, math.nan): cp.UNSUPPORTED,
        command(cp.MAV_CMD_REQUEST_MESSAGE, 259.5): cp.UNSUPPORTED,
        command(176, 1, 4): cp.UNSUPPORTED,  # MAV_CMD_DO_SET_MODE: not a camera's
        command(cp.MAV_CMD_CAMERA_TRACK_RECTANGLE, 0.5, 0.5, 0.4, 0.6): cp.DENIED,
        command(cp.MAV_CMD_CAMERA_TRACK_RECTANGLE, math.nan, 0, 1, 1): cp.DENIED,
        command(cp.MAV_CMD_CAMERA_TRACK_POINT, 1.5, 0.5): cp.DENIED,
        command(cp.MAV_CMD_SET_MESSAGE_INTERVAL, cp.CAMERA_TRACKING_IMAGE_STATUS, 5.0): cp.DENIED,
        command(cp.MAV_CMD_SET_MESSAGE_INTERVAL, 33, 1e6): cp.UNSUPPORTED,
        command(cp.MAV_CMD_VIDEO_START_STREAMING, math.nan): cp.DENIED,
    }
    for asked, result in refused.items():
        answer = cp.answer(asked, CAMERA, 0, TRACKS, CONTEXT)
        assert answer.result == result, asked
        assert [m.name for m in answer.messages] == ["command_ack"]
        assert fields(answer.messages[0])["result"] == result
        assert answer.selection is None
        assert answer.interval is None


def test_a_rectangle_or_a_point_selects_the_track_there_and_nothing_elsewhere() -> None:
    assert CAMERA is not None
    around_the_car = command(cp.MAV_CMD_CAMERA_TRACK_RECTANGLE, 0.05, 0.1, 0.25, 0.4)
    answer = cp.answer(around_the_car, CAMERA, 0, TRACKS, CONTEXT)
    assert (answer.result, answer.selection) == (cp.ACCEPTED, (3,))
    on_the_person = command(cp.MAV_CMD_CAMERA_TRACK_POINT, 0.72, 0.68, 0.01)
    assert cp.answer(on_the_person, CAMERA, 0, TRACKS, CONTEXT).selection == (5,)
    # A tap beside the person, within its radius: the nearest centre.
    beside = command(cp.MAV_CMD_CAMERA_TRACK_POINT, 0.76, 0.68, 0.05)
    assert cp.answer(beside, CAMERA, 0, TRACKS, CONTEXT).selection == (5,)
    # Nothing there (or no frame yet): FAILED, and the target is left as it was.
    empty = command(cp.MAV_CMD_CAMERA_TRACK_RECTANGLE, 0.4, 0.0, 0.6, 0.2)
    assert cp.answer(empty, CAMERA, 0, TRACKS, CONTEXT).result == cp.FAILED
    assert cp.answer(around_the_car, CAMERA, 0, TRACKS, None).result == cp.FAILED
    assert cp.answer(around_the_car, CAMERA, 0, (), CONTEXT).selection is None
    stop = cp.answer(command(cp.MAV_CMD_CAMERA_STOP_TRACKING), CAMERA, 0, TRACKS, CONTEXT)
    assert (stop.result, stop.selection) == (cp.ACCEPTED, (None,))


def test_the_whole_frame_picks_the_box_that_fills_it_best() -> None:
    whole = (0.0, 0.0, 1.0, 1.0)
    assert cp.track_at(TRACKS, CONTEXT, whole, point=False) == 3  # the larger box


def record(track_id: int, box: Any) -> Dict[str, Any]:
    return {
        "track_id": track_id,
        "class": "car",
        "seen": box is not None,
        "box_xyxy": box,
        "best_score": 0.9,
        "first_seen_local_ns": 0,
        "lat_deg": 48.5,
        "lon_deg": 9.0,
        "sigma_m": 1.0,
        "course_deg": None,
        "velocity_north_mps": None,
        "velocity_east_mps": None,
    }


def tracks_at(t_s: float) -> Dict[str, Any]:
    return {
        "frame_index": 7,
        "t_exposure_local_ns": int(t_s * 1e9),
        "tracks": [record(3, [100.0, 100.0, 200.0, 150.0])],
    }


def test_an_interval_turns_a_tracking_message_off_sets_the_period_and_gives_it_back() -> None:
    config = TargetsConfig(announce=(), target_classes=("car",), target_hz=2.0)
    state = select(TargetsState(), 3)

    def names(state: TargetsState, times: List[float]) -> List[List[str]]:
        out = []
        for t in times:
            state, sent = on_tracks(state, tracks_at(t), CONTEXT, config)
            out.append([m.name for m in sent])
        return out

    times = [0.0, 0.25, 0.5, 0.75, 1.0]
    both = ["camera_tracking_geo_status", "camera_tracking_image_status"]
    assert names(state, times) == [both, [], both, [], both]  # 2 Hz
    image_off = set_interval(state, "image", -1.0)
    assert names(image_off, times)[0] == ["camera_tracking_geo_status"]
    four_hz = set_interval(state, "image", 250_000.0)
    assert names(four_hz, times) == [both] * 5
    back = set_interval(set_interval(image_off, "image", 250_000.0), "image", 0.0)
    assert names(back, times) == [both, [], both, [], both]


def test_the_annotated_video_is_the_stream_announced_where_none_is_configured() -> None:
    video = VideoOutConfig(
        enabled=True, url="udp://192.168.1.20:5601", width_px=960, height_px=540, rate_hz=10
    )
    identity = cp.identity_of(MavlinkCameraConfig(), CameraConfig(), "1.2.3", video)
    assert identity is not None
    assert identity.stream is not None
    stream = identity.stream
    assert (stream.kind, stream.uri, stream.encoding) == ("rtp-udp", "5601", "h264")
    assert (stream.width_px, stream.height_px, stream.framerate_hz) == (960, 540, 10)
    assert stream.bitrate_bps == 2_000_000  # the encoder's, as VIDEO_STREAM_INFORMATION says
    assert identity.flags & cp.CAMERA_CAP_FLAGS_HAS_VIDEO_STREAM
    # A configured stream (an RTSP server beside the service) stays; its size is the video's.
    rtsp = MavlinkCameraConfig(stream="rtsp", stream_uri="rtsp://10.0.0.2:8554/live")
    kept = cp.identity_of(rtsp, CameraConfig(), "1.2.3", video)
    assert kept is not None
    assert kept.stream is not None
    assert (kept.stream.kind, kept.stream.uri, kept.stream.width_px) == (
        "rtsp",
        "rtsp://10.0.0.2:8554/live",
        960,
    )
    # The video off: no stream unless one is configured.
    off = cp.identity_of(MavlinkCameraConfig(), CameraConfig(), "1.2.3", VideoOutConfig())
    assert off is not None
    assert off.stream is None
