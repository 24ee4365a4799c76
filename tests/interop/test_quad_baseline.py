"""The NumPy baseline of `lab bench --only quad` (lab/bench/quad_numpy.py) is the same model as the
Rust one (sitl::dynamics + sitl::control), so the speed-up the bench reports compares like with
like.

Both fly the bench's mission (take-off from the ground to 10 m, then a new horizontal velocity and
heading every simulated second, different per vehicle) from the same initial states; the Rust
trajectory comes from the hidden developer option `lab bench --only quad --trace-json STEPS`, the
NumPy one from `quad_numpy.trace`. Every state variable and motor command of every vehicle is
compared every 10 steps.

Tolerance: the two implementations agree to about 1e-13 (m, m/s, quaternion, normalised
commands) over the 7 s trace: they differ only in rounding (operation order, nalgebra's 4x4
inverse against LAPACK's, libm against NumPy's transcendental functions), and the closed loop is
stable, so rounding differences do not grow. The bounds below (1e-9 for positions, velocities,
quaternion and commands, 1e-8 rad/s for body rates, 1e-6 rad/s for rotor speeds of about
800 rad/s) leave four orders of magnitude of headroom for rounding, while any real difference in
the model shows up far above them: a 1 % change of a single PX4 gain moves the trajectory by
1e-5 m or more within 5 s (checked below with MC_ROLLRATE_D).

The Rust tool is HMAAC_LAB_BIN if set, else the debug `lab` that `cargo build -p lab` makes (a
no-op after scripts/test's `cargo test`).
"""

import importlib.util
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
SCRIPT = ROOT / "lab" / "bench" / "quad_numpy.py"

VEHICLES = 12  # two rows of the home grid
STEPS = 7000  # 4 s take-off, then 3 velocity legs
# Per trace column: the largest allowed |Rust - NumPy|.
TOLERANCE = {
    "px": 1e-9, "py": 1e-9, "pz": 1e-9, "vx": 1e-9, "vy": 1e-9, "vz": 1e-9,
    "qw": 1e-9, "qx": 1e-9, "qy": 1e-9, "qz": 1e-9,
    "wx": 1e-8, "wy": 1e-8, "wz": 1e-8,
    "r0": 1e-6, "r1": 1e-6, "r2": 1e-6, "r3": 1e-6,
    "landed": 0.0, "u0": 1e-9, "u1": 1e-9, "u2": 1e-9, "u3": 1e-9,
}


@pytest.fixture(scope="session")
def quad_numpy():
    spec = importlib.util.spec_from_file_location("quad_numpy", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="session")
def lab_bin():
    if "HMAAC_LAB_BIN" in os.environ:
        path = Path(os.environ["HMAAC_LAB_BIN"])
    else:
        subprocess.run(["cargo", "build", "--quiet", "--locked", "-p", "lab", "--bin", "lab"],
                       cwd=ROOT, check=True)
        target = Path(os.environ.get("CARGO_TARGET_DIR", ROOT / "target"))
        path = target / "debug" / "lab"
    if not path.exists():
        pytest.fail(f"{path} not found: build it with `cargo build -p lab` or set HMAAC_LAB_BIN")
    return path


@pytest.fixture(scope="session")
def traces(lab_bin, quad_numpy):
    """(Rust trace, NumPy trace); the two run at the same time (the debug Rust build is slow)."""
    rust = subprocess.Popen([str(lab_bin), "bench", "--only", "quad", "--vehicles", str(VEHICLES),
                             "--trace-json", str(STEPS)], stdout=subprocess.PIPE, text=True)
    numpy_ = quad_numpy.trace(VEHICLES, STEPS)
    stdout, _ = rust.communicate()
    assert rust.returncode == 0, f"lab bench --trace-json exited with {rust.returncode}"
    return json.loads(stdout), numpy_


def deviation(a, b):
    """Largest |a - b| per column name."""
    a, b = np.asarray(a["trace"]), np.asarray(b["trace"])
    assert a.shape == b.shape
    return np.abs(a - b).max(axis=0)


def test_traces_cover_the_same_samples(traces):
    rust, numpy_ = traces
    for key in ("physics_hz", "vehicles", "steps", "every", "columns"):
        assert rust[key] == numpy_[key], key
    a, b = np.asarray(rust["trace"]), np.asarray(numpy_["trace"])
    assert a.shape == (VEHICLES * STEPS // rust["every"], len(rust["columns"]))
    assert (a[:, :2] == b[:, :2]).all()  # same (step, vehicle) in every row


def test_the_mission_is_not_trivial(traces):
    """Take-off from the ground, climb to about 10 m, then flying and turning, differently per
    vehicle: a trace that exercises the ground contact, the climb limits and every loop."""
    rust, _ = traces
    a = np.asarray(rust["trace"])
    col = {c: i for i, c in enumerate(rust["columns"])}
    first = a[a[:, 0] == 10]
    last = a[a[:, 0] == STEPS]
    assert (first[:, col["landed"]] == 1.0).all()
    assert (last[:, col["landed"]] == 0.0).all()
    assert np.allclose(last[:, col["pz"]], -10.0, atol=0.5)
    speeds = np.hypot(last[:, col["vx"]], last[:, col["vy"]])
    assert (speeds > 0.5).all() and np.ptp(speeds) > 0.5
    assert len({round(x, 6) for x in last[:, col["qz"]]}) == VEHICLES


def test_numpy_model_matches_rust_model(traces):
    rust, numpy_ = traces
    dev = deviation(rust, numpy_)
    bad = {c: (float(dev[i]), TOLERANCE[c]) for i, c in enumerate(rust["columns"])
           if c in TOLERANCE and not dev[i] <= TOLERANCE[c]}
    assert not bad, f"|Rust - NumPy| above tolerance (deviation, tolerance): {bad}"


def test_tolerance_would_catch_a_one_percent_gain_change(traces, quad_numpy):
    vehicles, steps = 2, 5000
    rust = dict(traces[0])
    rows = np.asarray(rust["trace"])
    rust["trace"] = rows[(rows[:, 1] < vehicles) & (rows[:, 0] <= steps)]
    perturbed = quad_numpy.trace(vehicles, steps, {"MC_ROLLRATE_D": 0.003 * 1.01})
    dev = deviation(rust, perturbed)
    cols = rust["columns"]
    worst = max(dev[cols.index(c)] / TOLERANCE[c] for c in ("px", "py", "pz", "vx", "vy", "vz"))
    assert worst > 1e3, f"a 1 % gain change moved the trajectory by only {worst:.3g} tolerances"


def test_baseline_cli_prints_one_json_object():
    done = subprocess.run([sys.executable, str(SCRIPT), "--vehicles", "3", "--seconds", "0.05"],
                          check=True, capture_output=True, text=True)
    out = json.loads(done.stdout)
    figure = out["numpy_quad_vehicle_steps_per_s"]
    assert isinstance(figure, float) and np.isfinite(figure) and figure > 0.0
    assert out["numpy_vehicles"] == 3 and out["numpy_physics_hz"] == 1000
