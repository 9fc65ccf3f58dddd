"""The message table and the vehicle state: altitude sources, their priority, gimbal frames."""

from __future__ import annotations

import math
from dataclasses import replace
from types import SimpleNamespace
from typing import Any

import pytest

from onboard.config import default_config
from onboard.core.geometry import quat_from_euler_deg
from onboard.core.isa import pressure_hpa_at
from onboard.core.mavlink_map import HANDLERS, observations
from onboard.core.telemetry import Telemetry

MS = 1_000_000
DEFAULTS = default_config()


def msg(**fields: Any) -> SimpleNamespace:
    return SimpleNamespace(**fields)


def position(
    t_ms: int,
    relative_m: float,
    amsl_m: float = 400.0,
    lat_deg: float = 48.5216,
    lon_deg: float = 9.0576,
) -> SimpleNamespace:
    return msg(
        time_boot_ms=t_ms,
        lat=round(lat_deg * 1e7),
        lon=round(lon_deg * 1e7),
        alt=int(amsl_m * 1000),
        relative_alt=int(relative_m * 1000),
        vx=0,
        vy=0,
        vz=0,
        hdg=0,
    )


def rangefinder(
    t_ms: int, distance_m: float, max_m: float = 50.0, orientation: int = 25
) -> SimpleNamespace:
    return msg(
        time_boot_ms=t_ms,
        min_distance=20,
        max_distance=int(max_m * 100),
        current_distance=int(distance_m * 100),
        orientation=orientation,
    )


def attitude(
    t_ms: int, roll_deg: float = 0.0, pitch_deg: float = 0.0, yaw_deg: float = 0.0
) -> SimpleNamespace:
    return msg(
        time_boot_ms=t_ms,
        roll=math.radians(roll_deg),
        pitch=math.radians(pitch_deg),
        yaw=math.radians(yaw_deg),
    )


def terrain_report(
    ground_amsl_m: float, height_m: float, lat_deg: float = 48.5216, lon_deg: float = 9.0576
) -> SimpleNamespace:
    """A report of the ground below the vehicle (where position() puts it) by default."""
    return msg(
        lat=int(lat_deg * 1e7),
        lon=int(lon_deg * 1e7),
        spacing=100,
        terrain_height=ground_amsl_m,
        current_height=height_m,
        pending=0,
        loaded=504,
    )


def feed(telemetry: Telemetry, kind: str, message: SimpleNamespace, arrival_ms: int) -> None:
    telemetry.handle(kind, message, arrival_ms * MS)


def test_every_handler_survives_a_message_without_fields() -> None:
    for kind in HANDLERS:
        assert observations(kind, msg()) == []
    assert observations("NOT_A_MESSAGE", msg()) == []


def test_relative_altitude_is_above_home_not_the_ground() -> None:
    found = observations("GLOBAL_POSITION_INT", position(1000, 42.5))
    by_channel = {o.channel: o for o in found}
    assert by_channel["altitude_relative"].value == (42.5,)
    assert by_channel["altitude_amsl"].value == (400.0,)
    assert by_channel["altitude_relative"].remote_ns == 1000 * MS


def test_side_looking_rangefinders_are_not_altitude() -> None:
    assert observations("DISTANCE_SENSOR", rangefinder(10, 12.0, orientation=0)) == []


def test_px4_altitude_nan_terrain_is_unknown() -> None:
    found = observations(
        "ALTITUDE",
        msg(
            time_usec=5_000_000,
            altitude_monotonic=1.0,
            altitude_amsl=400.0,
            altitude_local=1.0,
            altitude_relative=1.0,
            altitude_terrain=math.nan,
            bottom_clearance=math.nan,
        ),
    )
    # Its height above home is GLOBAL_POSITION_INT.relative_alt's (PX4 sends both).
    assert [o.channel for o in found] == ["altitude_amsl", "altitude_relative"]


def test_gimbal_flags_choose_the_frame() -> None:
    q = list(quat_from_euler_deg(0, -45, 0))
    vehicle = observations("GIMBAL_DEVICE_ATTITUDE_STATUS", msg(time_boot_ms=1, flags=32, q=q))
    earth = observations("GIMBAL_DEVICE_ATTITUDE_STATUS", msg(time_boot_ms=1, flags=64, q=q))
    legacy_lock = observations("GIMBAL_DEVICE_ATTITUDE_STATUS", msg(time_boot_ms=1, flags=16, q=q))
    assert vehicle[0].frame == "yaw_vehicle"
    assert earth[0].frame == "yaw_earth"
    assert legacy_lock[0].frame == "yaw_earth"


def flying(config_changes: Any = None) -> Telemetry:
    telemetry_config = (
        DEFAULTS.telemetry
        if config_changes is None
        else replace(DEFAULTS.telemetry, **config_changes)
    )
    telemetry = Telemetry(telemetry_config, DEFAULTS.camera)
    # Ten pressure samples on the ground first: the barometric reference.
    for i in range(10):
        feed(
            telemetry,
            "SCALED_PRESSURE",
            msg(time_boot_ms=100 + i, press_abs=pressure_hpa_at(400.0)),
            100 + i,
        )
    return telemetry


def test_the_rangefinder_wins_within_its_range_corrected_for_tilt() -> None:
    telemetry = flying()
    for t in (1000, 1100):
        feed(telemetry, "ATTITUDE", attitude(t, roll_deg=10.0), t)
        feed(telemetry, "GLOBAL_POSITION_INT", position(t, 30.0), t)
        feed(telemetry, "DISTANCE_SENSOR", rangefinder(t, 20.0), t)
    state = telemetry.state_at(1100 * MS)
    assert state.altitude_source == "rangefinder"
    assert state.altitude_agl_m == pytest.approx(20.0 * math.cos(math.radians(10.0)), abs=1e-3)
    assert state.altitude_relative_m == pytest.approx(30.0)
    # Every source with data is listed; the barometer's last sample is from the
    # ground a second ago: listed with its age, not chosen.
    assert [c.source for c in state.altitude_candidates] == [
        "rangefinder",
        "relative",
        "barometric",
    ]
    assert state.altitude_candidates[2].age_ns > DEFAULTS.telemetry.max_age_ms * MS


def test_ardupilots_rangefinder_message_stands_in_where_no_distance_sensor_is() -> None:
    telemetry = flying()
    for t in (1000, 1100):
        feed(telemetry, "ATTITUDE", attitude(t), t)
        feed(telemetry, "GLOBAL_POSITION_INT", position(t, 30.0), t)
        feed(telemetry, "RANGEFINDER", msg(distance=20.5, voltage=1.2), t)
    state = telemetry.state_at(1100 * MS)
    assert state.altitude_source == "rangefinder"
    assert state.altitude_agl_m == pytest.approx(20.5)
    # Beyond [telemetry] rangefinder_max_m (40 m) it is nothing in range: the next source.
    for t in (1200, 1300):
        feed(telemetry, "GLOBAL_POSITION_INT", position(t, 30.0), t)
        feed(telemetry, "RANGEFINDER", msg(distance=41.0, voltage=1.2), t)
    assert telemetry.state_at(1300 * MS).altitude_source == "relative"
    # Where DISTANCE_SENSOR is heard too (ArduPilot sends both), it is the one believed:
    # it has its time, orientation and range.
    for t in (1400, 1500):
        feed(telemetry, "GLOBAL_POSITION_INT", position(t, 30.0), t)
        feed(telemetry, "RANGEFINDER", msg(distance=19.0, voltage=1.2), t)
        feed(telemetry, "DISTANCE_SENSOR", rangefinder(t, 22.0), t)
    state = telemetry.state_at(1500 * MS)
    assert (state.altitude_source, state.altitude_agl_m) == ("rangefinder", pytest.approx(22.0))


def test_a_rangefinder_message_out_of_physics_is_a_counted_rejection() -> None:
    telemetry = flying()
    feed(telemetry, "RANGEFINDER", msg(distance=-3.0, voltage=1.2), 1000)
    feed(telemetry, "RANGEFINDER", msg(distance=float("nan"), voltage=1.2), 1000)
    assert telemetry.gates.rejected == {
        "rangefinder_ardupilot: distance outside the envelope": 1,
        "rangefinder_ardupilot: not finite": 1,
    }
    assert telemetry.state_at(1000 * MS).altitude_agl_m is None


def test_out_of_range_falls_back_to_terrain_then_relative() -> None:
    telemetry = flying()
    for t in (1000, 1100):
        feed(telemetry, "GLOBAL_POSITION_INT", position(t, 90.0, amsl_m=491.0), t)
        feed(telemetry, "DISTANCE_SENSOR", rangefinder(t, 50.01, max_m=50.0), t)
    assert telemetry.state_at(1100 * MS).altitude_source == "relative"
    feed(telemetry, "TERRAIN_REPORT", terrain_report(420.0, 71.0), 1100)
    state = telemetry.state_at(1100 * MS)
    assert state.altitude_source == "terrain"
    assert state.altitude_agl_m == 71.0


HOME = msg(latitude=485216000, longitude=90576000, altitude=400_000)


def test_terrain_is_the_height_above_home_less_the_rise_of_the_ground() -> None:
    telemetry = flying()
    feed(telemetry, "HOME_POSITION", HOME, 900)
    # The terrain database says 398 m at home (GPS gave home 400 m AMSL at arming).
    feed(telemetry, "TERRAIN_REPORT", terrain_report(398.0, 2.0, 48.5216, 9.0576), 950)
    # Flying 90 m above home over ground at 420 m: 90 - (420 - 398) = 68 m above it,
    # where GPS AMSL less the ground would say 75.5 and the late report 70.
    for t, relative in ((1000, 89.5), (1100, 90.0)):
        away = position(t, relative, amsl_m=495.5, lat_deg=48.53, lon_deg=9.06)
        feed(telemetry, "GLOBAL_POSITION_INT", away, t)
    feed(telemetry, "TERRAIN_REPORT", terrain_report(420.0, 70.0, 48.53, 9.06), 1100)
    state = telemetry.state_at(1100 * MS)
    assert state.altitude_source == "terrain"
    assert state.altitude_agl_m == pytest.approx(68.0)


def test_after_landing_at_home_the_height_above_the_terrain_is_zero() -> None:
    telemetry = flying()
    feed(telemetry, "HOME_POSITION", HOME, 900)
    feed(telemetry, "TERRAIN_REPORT", terrain_report(398.0, 6.4, 48.5216, 9.0576), 950)
    for t in (1000, 1100):  # landed: 0 m above home, GPS AMSL 6.4 m off
        feed(telemetry, "GLOBAL_POSITION_INT", position(t, 0.0, amsl_m=404.4), t)
    assert telemetry.state_at(1100 * MS).altitude_agl_m == pytest.approx(0.0)


def test_without_the_ground_at_home_the_report_is_taken_as_it_is() -> None:
    telemetry = flying()
    for t in (1000, 1100):
        away = position(t, 90.0, amsl_m=495.5, lat_deg=48.53, lon_deg=9.06)
        feed(telemetry, "GLOBAL_POSITION_INT", away, t)
    feed(telemetry, "TERRAIN_REPORT", terrain_report(420.0, 70.0, 48.53, 9.06), 1100)
    assert telemetry.state_at(1100 * MS).altitude_agl_m == pytest.approx(70.0)


def test_configured_priority_is_obeyed() -> None:
    telemetry = flying({"altitude_priority": ("barometric", "rangefinder")})
    amsl = 400.0 + 25.0
    for t in (1000, 1100):
        feed(telemetry, "SCALED_PRESSURE", msg(time_boot_ms=t, press_abs=pressure_hpa_at(amsl)), t)
        feed(telemetry, "DISTANCE_SENSOR", rangefinder(t, 24.0), t)
    state = telemetry.state_at(1100 * MS)
    assert state.altitude_source == "barometric"
    assert state.altitude_agl_m == pytest.approx(25.0, abs=0.01)


def test_a_stale_source_is_skipped_and_named() -> None:
    telemetry = flying()
    feed(telemetry, "DISTANCE_SENSOR", rangefinder(1000, 20.0), 1000)
    feed(telemetry, "GLOBAL_POSITION_INT", position(1000, 30.0), 1000)
    feed(telemetry, "GLOBAL_POSITION_INT", position(2500, 31.0), 2500)
    feed(telemetry, "GLOBAL_POSITION_INT", position(2600, 31.5), 2600)
    state = telemetry.state_at(2600 * MS)
    # The rangefinder's last word is 1.6 s old (max_age 500 ms): not used.
    assert state.altitude_source == "relative"
    assert state.altitude_agl_m == pytest.approx(31.5)
    assert state.altitude_candidates[0].source == "rangefinder"


def test_nothing_known_is_none_not_a_guess() -> None:
    state = Telemetry(DEFAULTS.telemetry, DEFAULTS.camera).state_at(5 * MS)
    assert state.altitude_agl is None
    assert state.off_nadir_deg is None
    assert state.attitude is None


def test_state_between_messages_is_interpolated() -> None:
    telemetry = flying()
    feed(telemetry, "GLOBAL_POSITION_INT", position(1000, 10.0), 1000)
    feed(telemetry, "GLOBAL_POSITION_INT", position(1100, 10.5), 1100)  # a 5 m/s climb
    state = telemetry.state_at(1040 * MS)
    assert state.altitude_relative_m == pytest.approx(10.2)


def test_gimbal_off_nadir_with_vehicle_yaw() -> None:
    telemetry = flying()
    q = list(quat_from_euler_deg(0, -60, 0))
    for t in (1000, 1100):
        feed(telemetry, "ATTITUDE", attitude(t, roll_deg=5.0, pitch_deg=-8.0, yaw_deg=120.0), t)
        feed(telemetry, "GIMBAL_DEVICE_ATTITUDE_STATUS", msg(time_boot_ms=t, flags=32, q=q), t)
    state = telemetry.state_at(1050 * MS)
    assert state.gimbal_frame == "yaw_vehicle"
    assert state.off_nadir_deg == pytest.approx(30.0)


def test_legacy_mount_status_in_centidegrees() -> None:
    telemetry = flying()
    for t in (1000, 1100):
        feed(telemetry, "ATTITUDE", attitude(t), t)
        feed(
            telemetry,
            "MOUNT_STATUS",
            msg(target_system=0, target_component=0, pointing_a=-7000, pointing_b=0, pointing_c=0),
            t,
        )
    assert telemetry.state_at(1100 * MS).off_nadir_deg == pytest.approx(20.0)


def test_fixed_mount_tilts_with_the_airframe() -> None:
    camera = replace(DEFAULTS.camera, mount="fixed", fixed_pitch_deg=-90.0)
    telemetry = Telemetry(DEFAULTS.telemetry, camera)
    for t in (1000, 1100):
        feed(telemetry, "ATTITUDE", attitude(t, pitch_deg=-12.0), t)
    state = telemetry.state_at(1100 * MS)
    assert state.gimbal_frame == "body"
    assert state.off_nadir_deg == pytest.approx(12.0)


def climb_late(with_timesync: bool) -> Telemetry:
    """1 m per 50 ms; the autopilot's clock reads local - 100 s; messages arrive 30 ms late."""
    telemetry = flying()
    for i in range(20):
        t_local_ms = 200_000 + 50 * i
        if with_timesync:
            sent = (t_local_ms - 1) * MS
            telemetry.add_timesync(sent, sent + MS - 100_000 * MS, sent + 2 * MS)
        feed(
            telemetry,
            "GLOBAL_POSITION_INT",
            position(t_local_ms - 100_000, float(i)),
            t_local_ms + 30,
        )
    return telemetry


def test_timesync_moves_samples_to_when_they_were_taken() -> None:
    telemetry = climb_late(with_timesync=True)
    state = telemetry.state_at((200_000 + 50 * 10) * MS)
    assert state.altitude_relative_m == pytest.approx(10.0, abs=1e-6)


def test_without_timesync_the_fastest_latency_is_the_offset() -> None:
    # Without TIMESYNC a constant latency cannot be told from the offset: the
    # samples sit at their arrival less nothing (here 30 ms late, 0.6 of a step).
    telemetry = climb_late(with_timesync=False)
    state = telemetry.state_at((200_000 + 50 * 10) * MS)
    assert state.altitude_relative_m == pytest.approx(10.0 - 30 / 50, abs=1e-6)
    estimate = telemetry.clock_estimate()
    assert estimate is not None
    assert estimate.source == "message_times"


def test_lags_only_while_streaming_attitude_has_not_reached_the_instant() -> None:
    telemetry = flying()
    assert not telemetry.lags(1000 * MS)  # no attitude at all: waiting cannot help
    feed(telemetry, "ATTITUDE", attitude(1000), 1000)
    assert telemetry.lags(1010 * MS)  # 10 ms past the newest sample: worth a short wait
    assert not telemetry.lags(500 * MS)  # reached: the state there is interpolated
    assert not telemetry.lags(6000 * MS)  # the stream stopped long ago: no use waiting


def test_a_report_without_a_time_takes_the_delay_of_the_timed_one_it_came_with() -> None:
    """A link that delivers 1.2 s of reports in one burst (the shared ArduPlane tlog):
    TERRAIN_REPORT has no time of its own, so on arrival five heights would lie within
    a few milliseconds, a slope of 60 m/s that extrapolation carries on. Stamped as the
    GLOBAL_POSITION_INT sent with each, they lie 240 ms apart as the autopilot made them."""
    telemetry = Telemetry(DEFAULTS.telemetry, DEFAULTS.camera)
    offset_ms = 5000
    for boot_ms in range(0, 1001, 100):  # prompt: the clock's lower envelope, no latency
        feed(telemetry, "GLOBAL_POSITION_INT", position(boot_ms, 60.0), boot_ms + offset_ms)
    heights = (60.0, 59.75, 59.5, 59.25, 59.0)
    last_ms = 2960
    for k, height in enumerate(heights):
        boot_ms = 2000 + 240 * k
        arrival_ms = last_ms + offset_ms + 4 * k  # all within 16 ms of the last one's time
        feed(telemetry, "GLOBAL_POSITION_INT", position(boot_ms, 60.0), arrival_ms)
        feed(telemetry, "TERRAIN_REPORT", terrain_report(400.0, height), arrival_ms + 1)
    between = telemetry.state_at((offset_ms + 2360) * MS)
    assert between.altitude_source == "terrain"
    assert between.altitude_agl_m == pytest.approx(59.625, abs=0.01)
    # 100 ms past the newest: along the autopilot's own slope (about 1 m/s), not 50 m/s.
    after = telemetry.state_at((offset_ms + last_ms + 100) * MS)
    assert after.altitude_source == "terrain"
    assert after.altitude_agl_m == pytest.approx(59.0 - 0.104, abs=0.02)


def landed_state(state: int) -> SimpleNamespace:
    return msg(vtol_state=0, landed_state=state)


def heartbeat(armed: bool) -> SimpleNamespace:
    return msg(type=2, autopilot=3, base_mode=(128 if armed else 0) | 1, custom_mode=0,
               system_status=4)  # fmt: skip


def test_on_the_ground_the_height_is_zero_with_the_landed_source() -> None:
    """EXTENDED_SYS_STATE says ON_GROUND: 0 m, whatever the relative altitude or a
    barometer says; IN_AIR: the sources again; a stream that stopped holds nothing."""
    telemetry = flying()
    for t in (1000, 1100):
        feed(telemetry, "ATTITUDE", attitude(t), t)
        feed(telemetry, "GLOBAL_POSITION_INT", position(t, -2.6), t)
        feed(telemetry, "EXTENDED_SYS_STATE", landed_state(1), t)
    state = telemetry.state_at(1100 * MS)
    assert (state.altitude_source, state.altitude_agl_m) == ("landed", 0.0)
    assert state.altitude_candidates[1].source == "relative"  # still shown, not chosen
    for t in (1200, 1300):
        feed(telemetry, "GLOBAL_POSITION_INT", position(t, 5.0), t)
        feed(telemetry, "EXTENDED_SYS_STATE", landed_state(3), t)  # taking off
    state = telemetry.state_at(1300 * MS)
    assert (state.altitude_source, state.altitude_agl_m) == ("relative", pytest.approx(5.0))
    # The last report said ON_GROUND, then the stream stopped: after 3 s it says nothing.
    feed(telemetry, "EXTENDED_SYS_STATE", landed_state(1), 1400)
    for t in range(1500, 5000, 100):
        feed(telemetry, "GLOBAL_POSITION_INT", position(t, 30.0), t)
    assert telemetry.state_at(2000 * MS).altitude_source == "landed"
    assert telemetry.state_at(4900 * MS).altitude_source == "relative"
    # Undefined (0) is no word on the matter.
    assert observations("EXTENDED_SYS_STATE", landed_state(0)) == []


def test_ardupilots_land_complete_holds_until_the_vehicle_is_armed_again() -> None:
    telemetry = flying()
    for t in (1000, 1100):
        feed(telemetry, "HEARTBEAT", heartbeat(armed=True), t)
        feed(telemetry, "GLOBAL_POSITION_INT", position(t, 0.4), t)
    feed(telemetry, "STATUSTEXT", msg(severity=6, text="Land complete"), 1150)
    for t in range(1200, 60_000, 1000):  # a minute on the ground, disarmed
        feed(telemetry, "HEARTBEAT", heartbeat(armed=False), t)
        feed(telemetry, "GLOBAL_POSITION_INT", position(t, -2.64), t)
    state = telemetry.state_at(59_200 * MS)
    assert (state.altitude_source, state.altitude_agl_m) == ("landed", 0.0)
    assert telemetry.state_at(1100 * MS).altitude_source == "relative"  # before it
    feed(telemetry, "HEARTBEAT", heartbeat(armed=True), 60_000)
    feed(telemetry, "GLOBAL_POSITION_INT", position(60_000, 0.5), 60_000)
    assert telemetry.state_at(60_000 * MS).altitude_source == "relative"
    assert observations("STATUSTEXT", msg(severity=6, text="Throttle disarmed")) == []


def rangefinder_at(distance_m: float, boot_ms: int) -> SimpleNamespace:
    return msg(time_boot_ms=boot_ms, min_distance=20, max_distance=4000,
               current_distance=int(distance_m * 100), orientation=25, type=0, id=0,
               covariance=0)  # fmt: skip


def test_a_disarm_in_flight_is_no_landing_and_one_on_the_ground_is() -> None:
    """A disarmed HEARTBEAT says "landed" where the vehicle has not flown in the history
    held (on the runway) or disarmed where the rangefinder read its own height; a disarm
    while it read 40 m (a motor stop, a crash) is no word of the ground: the measured
    height is published as it falls. Without a rangefinder the height above home decides
    nothing (5.6 m above home on the ground after a real landing)."""
    telemetry = flying()
    for t in range(1000, 4000, 500):  # on the runway, never armed
        feed(telemetry, "HEARTBEAT", heartbeat(armed=False), t)
        feed(telemetry, "DISTANCE_SENSOR", rangefinder_at(0.25, t), t)
    assert telemetry.state_at(3500 * MS).altitude_source == "landed"
    for t in range(4000, 10_000, 100):  # armed, climbing to 40 m
        if t % 500 == 0:
            feed(telemetry, "HEARTBEAT", heartbeat(armed=True), t)
        feed(telemetry, "DISTANCE_SENSOR", rangefinder_at(0.25 + (t - 4000) / 150, t), t)
    for t in range(10_000, 12_000, 100):  # disarmed at 40 m, falling
        if t % 500 == 0:
            feed(telemetry, "HEARTBEAT", heartbeat(armed=False), t)
        feed(telemetry, "DISTANCE_SENSOR", rangefinder_at(40.0 - (t - 10_000) / 60, t), t)
    falling = telemetry.state_at(11_000 * MS)
    assert falling.altitude_source == "rangefinder"
    assert falling.altitude_agl_m == pytest.approx(40.0 - 1000 / 60, abs=0.02)
    for with_rangefinder in (True, False):
        telemetry = flying()
        for t in range(1000, 8000, 500):  # landed 5.6 m above home, then disarmed
            feed(telemetry, "HEARTBEAT", heartbeat(armed=t < 4000), t)
            feed(telemetry, "GLOBAL_POSITION_INT", position(t, 5.6), t)
            if with_rangefinder:
                feed(telemetry, "DISTANCE_SENSOR", rangefinder_at(0.3, t), t)
        landed = telemetry.state_at(7500 * MS)
        assert (landed.altitude_source, landed.altitude_agl_m) == ("landed", 0.0)


def test_a_terrain_report_of_another_place_is_not_the_height_below_the_vehicle() -> None:
    """ArduPilot answers a ground station's TERRAIN_CHECK with a TERRAIN_REPORT of the place
    asked (the shared ArduPlane tlog has two, 11 and 23 m away, 2 m off the vehicle's)."""
    telemetry = flying()
    for t in (1000, 1100, 1200):
        feed(telemetry, "GLOBAL_POSITION_INT", position(t, 50.0), t)
        feed(telemetry, "TERRAIN_REPORT", terrain_report(400.0, 51.2), t + 1)
    feed(telemetry, "TERRAIN_REPORT", terrain_report(400.5, 49.2, 48.5218, 9.0576), 1206)
    assert telemetry.gates.rejected == {
        "terrain: a report of another place": 1,
        "ground_amsl: a report of another place": 1,
    }
    state = telemetry.state_at(1300 * MS)
    assert state.altitude_source == "terrain"
    assert state.altitude_agl_m == pytest.approx(51.2)
