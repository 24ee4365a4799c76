"""pymavlink flies the real `sitl` binary the way it flies PX4 SITL: heartbeat, parameters,
arm, takeoff, offboard velocity, failsafe on setpoint loss, land, disarm; several vehicles;
and garbage thrown at every port."""

import math
import random
import socket
import time

from sitl_harness import (
    GCS_COMPID, GCS_SYSID, PX4_MODES, armed, command, mavutil, running_sitl, wait_for, wait_mode,
)

M = mavutil.mavlink
VELOCITY_ONLY = 0b0000_1101_1100_0111  # ignore position, acceleration, yaw, yaw rate (0x0DC7)


def test_heartbeat_identity_and_streams():
    with running_sitl() as sitl:
        conn = sitl.api()
        hb = wait_for(conn, "HEARTBEAT")
        assert hb.get_srcSystem() == 1 and hb.get_srcComponent() == 1
        assert hb.type == M.MAV_TYPE_QUADROTOR and hb.autopilot == M.MAV_AUTOPILOT_PX4
        assert hb.custom_mode == PX4_MODES["AUTO.LOITER"]
        assert hb.base_mode & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED and not armed(hb)
        assert hb.system_status == M.MAV_STATE_STANDBY
        for kind in ["SYS_STATUS", "EXTENDED_SYS_STATE", "LOCAL_POSITION_NED", "GLOBAL_POSITION_INT",
                     "ATTITUDE", "ATTITUDE_QUATERNION", "GPS_RAW_INT"]:
            wait_for(conn, kind, timeout=5)
        home = wait_for(conn, "HOME_POSITION", timeout=6)
        assert abs(home.latitude / 1e7 - 47.397742) < 1e-6
        gps = wait_for(conn, "GPS_RAW_INT", cond=lambda m: m.fix_type == 3)
        assert gps.satellites_visible >= 6
        status = wait_for(conn, "SYS_STATUS", cond=lambda m: m.onboard_control_sensors_health & M.MAV_SYS_STATUS_SENSOR_GPS)
        assert status.voltage_battery > 14000
        wait_for(conn, "BATTERY_STATUS", timeout=6)


def test_a_gcs_that_only_listens_sees_the_vehicle():
    # QGroundControl and MAVSDK only listen: the vehicle must stream to 14550 / 14540 by itself.
    with running_sitl() as sitl:
        gcs = sitl.connect(f"udpin:127.0.0.1:{sitl.gcs_remote()}")
        assert wait_for(gcs, "HEARTBEAT").get_srcSystem() == 1
        api = sitl.connect(f"udpin:127.0.0.1:{sitl.api_remote(0)}")
        assert wait_for(api, "LOCAL_POSITION_NED") is not None


def test_parameters_mission_version_interval_timesync_and_unknown_commands():
    with running_sitl() as sitl:
        conn = sitl.api()
        wait_for(conn, "HEARTBEAT")
        conn.mav.param_request_list_send(1, 1)
        names = {}
        while True:
            pv = conn.recv_match(type="PARAM_VALUE", blocking=True, timeout=2)
            if pv is None:
                break
            names[pv.param_id] = pv
            if len(names) == pv.param_count:
                break
        assert {"MIS_TAKEOFF_ALT", "COM_OF_LOSS_T", "COM_OBL_RC_ACT", "MAV_SYS_ID", "MAV_TYPE", "SYS_AUTOSTART"} <= set(names)
        # INT32 travels bytewise (PX4 encoding)
        sysid = names["MAV_SYS_ID"]
        assert sysid.param_type == M.MAV_PARAM_TYPE_INT32
        import struct
        assert struct.unpack("<i", struct.pack("<f", sysid.param_value))[0] == 1

        conn.mav.param_set_send(1, 1, b"MIS_TAKEOFF_ALT", 4.0, M.MAV_PARAM_TYPE_REAL32)
        echo = wait_for(conn, "PARAM_VALUE", cond=lambda m: m.param_id == "MIS_TAKEOFF_ALT")
        assert (echo.param_value, echo.param_type) == (4.0, M.MAV_PARAM_TYPE_REAL32)

        conn.mav.param_request_read_send(1, 1, b"_HASH_CHECK", -1)
        assert conn.recv_match(type="PARAM_VALUE", blocking=True, timeout=1.5) is None, "_HASH_CHECK stays unanswered"

        for mission_type in (0, 1, 2):
            conn.mav.mission_request_list_send(1, 1, mission_type)
            count = wait_for(conn, "MISSION_COUNT", cond=lambda m, t=mission_type: m.mission_type == t)
            assert count.count == 0

        assert command(conn, M.MAV_CMD_REQUEST_MESSAGE, 148) == M.MAV_RESULT_ACCEPTED
        version = wait_for(conn, "AUTOPILOT_VERSION")
        assert version.capabilities & M.MAV_PROTOCOL_CAPABILITY_MAVLINK2
        assert not version.capabilities & M.MAV_PROTOCOL_CAPABILITY_FTP

        assert command(conn, M.MAV_CMD_SET_MESSAGE_INTERVAL, 32, 200_000) == M.MAV_RESULT_ACCEPTED
        wait_for(conn, "LOCAL_POSITION_NED")
        t0, n = time.time(), 0
        while time.time() - t0 < 2.0:
            if conn.recv_match(type="LOCAL_POSITION_NED", blocking=True, timeout=0.5):
                n += 1
        assert 6 <= n <= 14, f"5 Hz asked, {n / 2} Hz seen"
        assert command(conn, M.MAV_CMD_SET_MESSAGE_INTERVAL, 9999, 1000) == M.MAV_RESULT_FAILED

        conn.mav.timesync_send(0, 123456789)
        ts = wait_for(conn, "TIMESYNC", cond=lambda m: m.ts1 == 123456789)
        assert ts.tc1 > 0

        assert command(conn, 31999) == M.MAV_RESULT_UNSUPPORTED, "an id outside common.xml"
        assert command(conn, M.MAV_CMD_DO_SET_SERVO, 1, 1500) == M.MAV_RESULT_UNSUPPORTED
        # commands for another system are not answered
        conn.mav.command_long_send(7, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
        assert conn.recv_match(type="COMMAND_ACK", blocking=True, timeout=1.0) is None


def stream_velocity(conn, vn, ve, seconds, rate_hz=25, until=None):
    """Streams LOCAL_NED velocity setpoints (vz = 0) for `seconds`; returns early when `until(msg)`."""
    end = time.time() + seconds
    next_send = 0.0
    while time.time() < end:
        now = time.time()
        if now >= next_send:
            conn.mav.set_position_target_local_ned_send(
                0, 1, 1, M.MAV_FRAME_LOCAL_NED, VELOCITY_ONLY, 0, 0, 0, vn, ve, 0, 0, 0, 0, 0, 0)
            next_send = now + 1.0 / rate_hz
        m = conn.recv_match(blocking=True, timeout=0.01)
        if until is not None and m is not None and until(m):
            return m
    return None


def test_full_flight_arm_takeoff_offboard_failsafe_land_disarm():
    with running_sitl(speed=2.0) as sitl:
        conn = sitl.api()
        wait_for(conn, "HEARTBEAT")
        assert command(conn, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, math.nan) == \
            M.MAV_RESULT_TEMPORARILY_REJECTED, "takeoff refused while disarmed"
        assert command(conn, M.MAV_CMD_DO_SET_MODE, 1, 6) == M.MAV_RESULT_TEMPORARILY_REJECTED, \
            "OFFBOARD refused without a setpoint stream"
        conn.mav.param_set_send(1, 1, b"MIS_TAKEOFF_ALT", 5.0, M.MAV_PARAM_TYPE_REAL32)
        wait_for(conn, "PARAM_VALUE", cond=lambda m: m.param_id == "MIS_TAKEOFF_ALT" and m.param_value == 5.0)
        wait_for(conn, "SYS_STATUS", cond=lambda m: m.onboard_control_sensors_health & M.MAV_SYS_STATUS_PREARM_CHECK)

        assert command(conn, M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_ACCEPTED
        assert armed(wait_for(conn, "HEARTBEAT", cond=armed))
        assert command(conn, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, math.nan) == M.MAV_RESULT_ACCEPTED
        wait_mode(conn, "AUTO.TAKEOFF")
        wait_mode(conn, "AUTO.LOITER", timeout=20)
        pos = wait_for(conn, "LOCAL_POSITION_NED")
        assert abs(-pos.z - 5.0) < 0.25, f"took off to MIS_TAKEOFF_ALT: {-pos.z}"
        wait_for(conn, "EXTENDED_SYS_STATE", cond=lambda m: m.landed_state == M.MAV_LANDED_STATE_IN_AIR)

        # offboard: setpoints first, then the mode switch, then 2 m/s north
        stream_velocity(conn, 2.0, 0.0, 0.5)
        conn.mav.command_long_send(1, 1, M.MAV_CMD_DO_SET_MODE, 0, 1, 6, 0, 0, 0, 0, 0)
        ack = stream_velocity(conn, 2.0, 0.0, 3.0, until=lambda m: m.get_type() == "COMMAND_ACK")
        assert ack is not None and ack.result == M.MAV_RESULT_ACCEPTED
        fast = stream_velocity(conn, 2.0, 0.0, 10.0,
                               until=lambda m: m.get_type() == "LOCAL_POSITION_NED" and abs(m.vx - 2.0) < 0.1)
        assert fast is not None, "reached 2 m/s north in offboard"
        hb = wait_for(conn, "HEARTBEAT")
        assert hb.custom_mode == PX4_MODES["OFFBOARD"]

        # setpoints stop: COM_OF_LOSS_T (1 s) later the vehicle holds position, reported as POSCTL
        wait_for(conn, "STATUSTEXT", cond=lambda m: "offboard" in m.text.lower(), timeout=5)
        hb = wait_mode(conn, "POSCTL", timeout=3)
        assert hb.system_status == M.MAV_STATE_CRITICAL, "failsafe shown"
        slow = wait_for(conn, "LOCAL_POSITION_NED", timeout=15, cond=lambda m: math.hypot(m.vx, m.vy) < 0.1)
        assert slow is not None

        assert command(conn, M.MAV_CMD_NAV_LAND) == M.MAV_RESULT_ACCEPTED
        wait_mode(conn, "AUTO.LAND")
        wait_for(conn, "EXTENDED_SYS_STATE", timeout=20, cond=lambda m: m.landed_state == M.MAV_LANDED_STATE_ON_GROUND)
        hb = wait_for(conn, "HEARTBEAT", timeout=10, cond=lambda m: not armed(m))
        assert hb.system_status == M.MAV_STATE_STANDBY, "auto-disarmed after touchdown"


def test_mavlink1_commands_are_accepted():
    with running_sitl() as sitl:
        conn = sitl.api()
        wait_for(conn, "HEARTBEAT")
        conn.mav.command_long_send(1, 1, M.MAV_CMD_REQUEST_MESSAGE, 0, 148, 0, 0, 0, 0, 0, 0, force_mavlink1=True)
        ack = wait_for(conn, "COMMAND_ACK", cond=lambda m: m.command == M.MAV_CMD_REQUEST_MESSAGE)
        assert ack.result == M.MAV_RESULT_ACCEPTED


def test_several_vehicles_have_distinct_ids_and_ports():
    with running_sitl(vehicles=3) as sitl:
        gcs = sitl.connect(f"udpin:127.0.0.1:{sitl.gcs_remote()}")
        seen = set()
        deadline = time.time() + 10
        while len(seen) < 3 and time.time() < deadline:
            hb = gcs.recv_match(type="HEARTBEAT", blocking=True, timeout=1)
            if hb:
                seen.add(hb.get_srcSystem())
        assert seen == {1, 2, 3}
        starts = set()
        for i in range(3):
            conn = sitl.api(i)
            assert command(conn, M.MAV_CMD_REQUEST_MESSAGE, 148, system=i + 1) == M.MAV_RESULT_ACCEPTED
            version = wait_for(conn, "AUTOPILOT_VERSION", system=i + 1)
            assert version.uid & 0xFF == i
            pos = wait_for(conn, "LOCAL_POSITION_NED", system=i + 1)
            starts.add((round(pos.x, 2), round(pos.y, 2)))
            assert 0 <= pos.x <= 100 and 0 <= pos.y <= 100, "starts inside the 100 m search area"
        assert len(starts) == 3, f"one start cell each: {starts}"


def test_garbage_on_every_port_does_not_stop_the_vehicles():
    with running_sitl(vehicles=2) as sitl:
        rng = random.Random(7)
        junk = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        good = mavutil.mavlink.MAVLink(None, srcSystem=GCS_SYSID, srcComponent=GCS_COMPID)
        frame = good.command_long_encode(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0).pack(good)
        bad_crc = bytearray(frame)
        bad_crc[-1] ^= 0xFF
        ports = [sitl.api_port(i) for i in range(2)] + [18570 + i + sitl.offset for i in range(2)]
        for _ in range(3000):
            port = rng.choice(ports)
            kind = rng.randrange(4)
            if kind == 0:
                data = bytes(rng.randrange(256) for _ in range(rng.randrange(1, 300)))
            elif kind == 1:
                data = bytes(bad_crc)
            elif kind == 2:
                data = b"\xfd" + bytes(rng.randrange(256) for _ in range(rng.randrange(0, 40)))
            else:
                data = frame[: rng.randrange(1, len(frame))]
            junk.sendto(data, ("127.0.0.1", port))
        junk.close()
        for i in range(2):
            conn = sitl.api(i)
            wait_for(conn, "HEARTBEAT", system=i + 1)
            assert command(conn, M.MAV_CMD_REQUEST_MESSAGE, 148, system=i + 1) == M.MAV_RESULT_ACCEPTED
        assert sitl.proc.poll() is None, "still running"
