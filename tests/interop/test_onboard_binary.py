"""The `onboard` binary against the real `sitl`, as a companion computer next to PX4: it brings
the vehicle to OFFBOARD (`--pilot hold`), commands a landing on SIGTERM, exits cleanly, and its
`.tlog` is read by pymavlink's mavlogdump.py."""

import os
import signal
import subprocess
import sys
from pathlib import Path

from sitl_harness import ROOT, mavutil, running_sitl, wait_mode

ONBOARD_BIN = Path(os.environ.get("ONBOARD_BIN", ROOT / "target" / "debug" / "onboard"))


def test_onboard_binary_flies_holds_lands_on_sigterm_and_records_a_tlog(tmp_path):
    with running_sitl(speed=3.0) as sitl:
        gcs = sitl.connect(f"udpin:127.0.0.1:{sitl.gcs_remote()}")
        config = tmp_path / "onboard.toml"
        config.write_text(f'[autopilot]\nurl = "udpout:127.0.0.1:{sitl.api_port(0)}"\n[flight]\ntakeoff_alt_m = 4.0\n')
        tlog = tmp_path / "onboard.tlog"
        proc = subprocess.Popen(
            [str(ONBOARD_BIN), "--config", str(config), "--vehicle", "0", "--pilot", "hold", "--tlog", str(tlog)],
            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env={**os.environ, "NO_COLOR": "1"},
        )
        try:
            wait_mode(gcs, "OFFBOARD", timeout=60)
            pos = gcs.recv_match(type="LOCAL_POSITION_NED", blocking=True, timeout=5)
            assert pos is not None and abs(-pos.z - 4.0) < 0.6, f"holding at the take-off height: {pos}"
            proc.send_signal(signal.SIGTERM)
            assert proc.wait(timeout=15) == 0, proc.stdout.read()
            wait_mode(gcs, "AUTO.LAND", timeout=10)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait()

    dump = subprocess.run(
        [sys.executable, "-m", "pymavlink.tools.mavlogdump", "--types", "HEARTBEAT,SET_POSITION_TARGET_LOCAL_NED,COMMAND_LONG",
         str(tlog)],
        check=True, capture_output=True, text=True, env={**os.environ, "MAVLINK20": "1"},
    )
    lines = dump.stdout.splitlines()
    assert any("SET_POSITION_TARGET_LOCAL_NED" in line for line in lines), dump.stdout[-2000:]
    assert any("HEARTBEAT" in line for line in lines)
    # the landing command (MAV_CMD_NAV_LAND = 21) is the last thing it sent
    assert any("COMMAND_LONG" in line and "command : 21" in line for line in lines), dump.stdout[-2000:]
    log = mavutil.mavlink_connection(str(tlog))
    first = log.recv_match(type="HEARTBEAT", blocking=False)
    assert first is not None and first._timestamp > 1.6e9, "tlog timestamps are Unix seconds"
