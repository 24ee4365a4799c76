"""Starting the real `sitl` binary on free ports and talking to it with pymavlink, as a PX4 SITL
user would. Imported by the sitl tests (not a test module itself)."""

import os
import random
import signal
import socket
import subprocess
import time
from contextlib import contextmanager
from pathlib import Path

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402  (MAVLINK20 must be set first)

ROOT = Path(__file__).resolve().parents[2]
SITL_BIN = Path(os.environ.get("SITL_BIN", ROOT / "target" / "debug" / "sitl"))

GCS_SYSID, GCS_COMPID = 245, 190


def ports_for(offset, vehicles):
    """Every port a sitl run with this offset binds or sends to."""
    ports = {14550 + offset}
    for i in range(vehicles):
        ports |= {14580 + i + offset, 18570 + i + offset, 14540 + min(i, 9) + offset}
    return ports


def port_free(port):
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        s.bind(("0.0.0.0", port))
        return True
    except OSError:
        return False
    finally:
        s.close()


def free_offset(vehicles):
    """A port offset whose ports are all free right now (probe and release)."""
    rng = random.Random()
    for _ in range(200):
        offset = rng.randrange(1000, 40000, 10)
        if all(port_free(p) for p in ports_for(offset, vehicles)):
            return offset
    raise RuntimeError("no free port offset found")


class Sitl:
    """A running sitl process."""

    def __init__(self, vehicles=1, speed=1.0, extra=()):
        if not SITL_BIN.exists():
            raise RuntimeError(f"{SITL_BIN} not found: run `cargo build -p sitl` or scripts/test")
        self.vehicles = vehicles
        self.offset = free_offset(vehicles)
        self.proc = subprocess.Popen(
            [str(SITL_BIN), "--vehicles", str(vehicles), "--speed", str(speed),
             "--port-offset", str(self.offset), "--config", str(ROOT / "config" / "sitl.toml"), *extra],
            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
            env={**os.environ, "RUST_LOG": "warn", "NO_COLOR": "1"},
        )
        self.connections = []

    def api_port(self, i):
        """The port vehicle i's API link binds (clients `udpout` to it)."""
        return 14580 + i + self.offset

    def api_remote(self, i):
        """Where vehicle i's API link streams before anyone talks to it (clients `udpin` here)."""
        return 14540 + min(i, 9) + self.offset

    def gcs_remote(self):
        return 14550 + self.offset

    def connect(self, url):
        conn = mavutil.mavlink_connection(url, source_system=GCS_SYSID, source_component=GCS_COMPID)
        self.connections.append(conn)
        return conn

    def api(self, i=0, timeout=15.0):
        """A pymavlink connection to vehicle i's API link that speaks first (PX4 latches the first
        sender), heartbeating until the vehicle answers: the process may still be binding its ports."""
        conn = self.connect(f"udpout:127.0.0.1:{self.api_port(i)}")
        deadline = time.time() + timeout
        while time.time() < deadline:
            if self.proc.poll() is not None:
                raise RuntimeError(f"sitl exited early: {self.output()}")
            conn.mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_GCS, mavutil.mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            if conn.recv_match(type="HEARTBEAT", blocking=True, timeout=0.3) is not None:
                return conn
        raise RuntimeError(f"vehicle {i} did not answer on port {self.api_port(i)}")

    def stop(self):
        """SIGTERM, then the exit code (0 = clean shutdown)."""
        for c in self.connections:
            c.close()
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        return self.proc.returncode

    def output(self):
        return self.proc.stdout.read() if self.proc.stdout else ""


@contextmanager
def running_sitl(**kwargs):
    sitl = Sitl(**kwargs)
    try:
        yield sitl
    finally:
        code = sitl.stop()
        assert code == 0, f"sitl exited with {code}: {sitl.output()}"


def wait_for(conn, kind, timeout=10.0, cond=lambda m: True, system=None):
    """The next message of type `kind` (from `system` if given) satisfying `cond`, or fail."""
    deadline = time.time() + timeout
    while time.time() < deadline:
        m = conn.recv_match(type=kind, blocking=True, timeout=max(0.05, deadline - time.time()))
        if m is None:
            continue
        if system is not None and m.get_srcSystem() != system:
            continue
        if cond(m):
            return m
    raise AssertionError(f"no {kind} satisfying the condition within {timeout} s")


def command(conn, cmd, *params, system=1, timeout=5.0):
    """Sends COMMAND_LONG and returns its COMMAND_ACK result."""
    p = list(params) + [0.0] * (7 - len(params))
    conn.mav.command_long_send(system, 1, cmd, 0, *p)
    ack = wait_for(conn, "COMMAND_ACK", timeout, cond=lambda m: m.command == cmd, system=system)
    return ack.result


PX4_MODES = {
    "POSCTL": 3 << 16,
    "AUTO.TAKEOFF": (4 << 16) | (2 << 24),
    "AUTO.LOITER": (4 << 16) | (3 << 24),
    "AUTO.LAND": (4 << 16) | (6 << 24),
    "OFFBOARD": 6 << 16,
}


def wait_mode(conn, mode, timeout=15.0, system=1):
    return wait_for(conn, "HEARTBEAT", timeout, cond=lambda m: m.custom_mode == PX4_MODES[mode], system=system)


def armed(hb):
    return bool(hb.base_mode & mavutil.mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
