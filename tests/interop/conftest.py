"""Fixtures for the pymavlink interop tests.

pymavlink's mavgen generates Python for msg/dialect/hmaac.xml (the same XML the Rust build uses)
into a temporary directory; the Rust side is the `hmaac-frames` tool (HMAAC_FRAMES_BIN, built by
scripts/test).
"""

import importlib.util
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
DIALECT = ROOT / "msg" / "dialect" / "hmaac.xml"


@pytest.fixture(scope="session")
def hmaac(tmp_path_factory):
    """The pymavlink module generated from hmaac.xml (wire protocol 2.0)."""
    out = tmp_path_factory.mktemp("pygen") / "hmaac.py"
    subprocess.run(
        [sys.executable, "-m", "pymavlink.tools.mavgen", "--lang=Python3", "--wire-protocol=2.0",
         "-o", str(out), str(DIALECT)],
        check=True, capture_output=True, text=True,
    )
    spec = importlib.util.spec_from_file_location("hmaac", out)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    assert module.WIRE_PROTOCOL_VERSION == "2.0"
    return module


@pytest.fixture(scope="session")
def frames_bin():
    """Path of the Rust `hmaac-frames` tool."""
    path = Path(os.environ.get("HMAAC_FRAMES_BIN", ROOT / "target" / "debug" / "hmaac-frames"))
    if not path.exists():
        pytest.fail(f"{path} not found: build it with `cargo build -p hmaac --bin hmaac-frames` "
                    "or run scripts/test")
    return path
