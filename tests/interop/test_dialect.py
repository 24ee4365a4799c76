"""Interop of the HMAAC dialect between our Rust codec and pymavlink (a third-party implementation).

Both directions, unsigned and signed: frames Rust encodes decode in pymavlink with equal field
values, frames pymavlink encodes decode in Rust with equal field values, and the Rust verifier
rejects and counts unsigned, forged and replayed frames from pymavlink.
"""

import json
import random
import struct
import subprocess
import time

import pytest

SEED = 20261212
SIGNING_EPOCH_UNIX_S = 1420070400


def f32(x):
    """x rounded to the nearest float32, as a Python float."""
    return struct.unpack("<f", struct.pack("<f", x))[0]


def run_tool(frames_bin, *args):
    done = subprocess.run([str(frames_bin), *map(str, args)], check=True, capture_output=True, text=True)
    return [json.loads(line) for line in done.stdout.splitlines() if line.strip()]


class Sink:
    """A file-like object that collects what pymavlink writes."""

    def __init__(self):
        self.data = bytearray()

    def write(self, b):
        self.data += b


# ----- random valid messages on the Python side (the rules of msg/dialect/hmaac.xml) -----

def grid_fields(rng):
    while True:
        side = rng.choice(range(1, 22, 2))
        channels = rng.randint(1, 8)
        if side * side * channels <= 512:
            break
    cells = side * side * channels
    bits = [0] * 64
    for n in range(cells):
        if rng.random() < 0.5:
            bits[n // 8] |= 1 << (n % 8)
    return side, channels, bits


def u8(rng):
    return rng.randint(0, 255)


def u32(rng):
    return rng.randint(0, 2**32 - 1)


def floats(rng, count, size, lo, hi):
    return [f32(rng.uniform(lo, hi)) for _ in range(count)] + [0.0] * (size - count)


def team_map_fields(rng):
    area_rows, area_cols = rng.randint(1, 1000), rng.choice([1, 7, 20, 64, 1000, rng.randint(1, 1000)])
    row_start = rng.randrange(area_rows)
    rows = rng.randint(1, min(255, area_rows - row_start, 1792 // area_cols))
    cells = [0] * 224
    for n in range(rows * area_cols):
        if rng.random() < 0.3:
            cells[n // 8] |= 1 << (n % 8)
    return area_rows, area_cols, row_start, rows, cells


def random_message(hmaac, rng):
    kind = rng.randrange(8)
    if kind == 7:
        area_rows, area_cols, row_start, rows, cells = team_map_fields(rng)
        return hmaac.MAVLink_hmaac_team_map_message(
            step=u32(rng), episode=u32(rng), area_rows=area_rows, area_cols=area_cols,
            row_start=row_start, target_system=u8(rng), target_component=u8(rng), rows=rows,
            cells=cells)
    if kind == 0:
        side, channels, bits = grid_fields(rng)
        count = rng.randint(0, 8)
        return hmaac.MAVLink_hmaac_observation_message(
            step=u32(rng), episode=u32(rng), scalars=floats(rng, count, 8, -4, 4),
            target_system=u8(rng), target_component=u8(rng), vehicle=rng.randint(0, 199), layout=2,
            scalar_count=count, grid_side=side, grid_channels=channels, grid=bits)
    if kind == 1:
        count = rng.randint(1, 16)
        return hmaac.MAVLink_hmaac_coordination_message(
            step=u32(rng), episode=u32(rng), action=floats(rng, count, 16, -1, 1),
            target_system=u8(rng), target_component=u8(rng), count=count)
    if kind == 2:
        count = rng.randint(1, 16)
        return hmaac.MAVLink_hmaac_coordination_gradient_message(
            step=u32(rng), episode=u32(rng), gradient=floats(rng, count, 16, -1e6, 1e6),
            target_system=u8(rng), target_component=u8(rng), vehicle=rng.randint(0, 199), count=count)
    if kind == 3:
        dim = rng.randint(1, 8)
        count = rng.randint(1, min(32, 56 // dim))
        valid = 0
        actions = [0.0] * 56
        for j in range(count):
            if rng.random() < 0.7:
                valid |= 1 << j
                actions[j * dim:(j + 1) * dim] = floats(rng, dim, dim, -1, 1)
        return hmaac.MAVLink_hmaac_peer_actions_message(
            step=u32(rng), episode=u32(rng), valid=valid, actions=actions, target_system=u8(rng),
            target_component=u8(rng), first_vehicle=rng.randint(0, 200 - count), count=count,
            action_dim=dim)
    if kind == 4:
        side, channels, bits = grid_fields(rng)
        return hmaac.MAVLink_hmaac_ego_grid_message(
            step=u32(rng), time_boot_ms=u32(rng), center_north=rng.randint(-1000, 1000),
            center_east=rng.randint(-1000, 1000), target_system=u8(rng), target_component=u8(rng),
            vehicle=rng.randint(0, 199), frame=rng.randint(0, 1), side=side, channels=channels, grid=bits)
    if kind == 5:
        collisions_uav, collisions_obstacle = rng.choice([0, 0, 1, 3]), rng.choice([0, 0, 1])
        flags = (1 if collisions_uav else 0) | (2 if collisions_obstacle else 0)
        return hmaac.MAVLink_hmaac_step_result_message(
            step=u32(rng), episode=u32(rng), reward=f32(rng.uniform(-300, 300)),
            reward_explore=f32(rng.uniform(0, 10)), reward_victim=f32(rng.uniform(0, 10)),
            reward_collision=f32(rng.uniform(-300, 0)), cell_north=rng.randint(-1000, 1000),
            cell_east=rng.randint(-1000, 1000), cells_new=rng.randint(0, 65535), target_system=u8(rng),
            target_component=u8(rng), vehicle=rng.randint(0, 199), victims_detected=u8(rng),
            victims_new=u8(rng), collisions_uav=collisions_uav, collisions_obstacle=collisions_obstacle,
            collision_flags=flags, done=rng.randint(0, 1))
    counters = [u32(rng) for _ in range(10)]
    return hmaac.MAVLink_hmaac_link_stats_message(
        u32(rng), *counters, f32(rng.uniform(0, 60000)), f32(rng.uniform(0, 60000)),
        u8(rng), u8(rng), rng.randint(0, 199))


def python_frames(hmaac, count, key=None, link_id=0, src=(7, 191)):
    """`count` random messages encoded by pymavlink; returns (bytes, [message dicts])."""
    rng = random.Random(SEED)
    sink = Sink()
    mav = hmaac.MAVLink(sink, srcSystem=src[0], srcComponent=src[1])
    if key is not None:
        mav.signing.secret_key = key
        mav.signing.sign_outgoing = True
        mav.signing.link_id = link_id
        mav.signing.timestamp = int((time.time() - SIGNING_EPOCH_UNIX_S) * 100_000)
    sent = []
    for _ in range(count):
        m = random_message(hmaac, rng)
        mav.send(m)
        sent.append((m.get_type(), m.to_dict()))
    return bytes(sink.data), sent


def assert_fields_equal(name, expected, got):
    for field, want in expected.items():
        if field == "mavpackettype":
            continue
        have = got[field]
        if isinstance(want, list):
            assert list(have) == list(want), f"{name}.{field}: {have} != {want}"
        elif isinstance(want, float) or isinstance(have, float):
            assert f32(have) == f32(want), f"{name}.{field}: {have!r} != {want!r}"
        else:
            assert have == want, f"{name}.{field}: {have!r} != {want!r}"


def key_bytes(seed):
    return bytes(random.Random(seed).randrange(256) for _ in range(32))


@pytest.fixture
def key_file(tmp_path):
    key = key_bytes(1)
    path = tmp_path / "cp.key"
    path.write_text(key.hex() + "\n")
    return key, path


# ----- Rust -> pymavlink -----

def rust_frames(frames_bin, tmp_path, *extra):
    out = tmp_path / "rust.bin"
    expected = run_tool(frames_bin, "encode", "--count", 140, "--seed", SEED, "--out", out, *extra)
    return out.read_bytes(), expected


def parse_all(hmaac, data, key=None):
    mav = hmaac.MAVLink(Sink())
    if key is not None:
        mav.signing.secret_key = key
    return mav, mav.parse_buffer(data) or []


def test_rust_frames_decode_in_pymavlink(hmaac, frames_bin, tmp_path):
    data, expected = rust_frames(frames_bin, tmp_path)
    _, msgs = parse_all(hmaac, data)
    assert len(msgs) == len(expected) == 140
    kinds = set()
    for m, want in zip(msgs, expected):
        assert m.get_type() == want["type"]
        assert m.get_srcSystem() == 1 and m.get_srcComponent() == 191
        assert_fields_equal(want["type"], want["fields"], m.to_dict())
        kinds.add(want["type"])
    assert len(kinds) == 8, f"every HMAAC message kind covered: {kinds}"


def test_signed_rust_frames_verify_in_pymavlink(hmaac, frames_bin, tmp_path, key_file):
    key, path = key_file
    data, expected = rust_frames(frames_bin, tmp_path, "--key-file", path, "--link-id", 5)
    mav, msgs = parse_all(hmaac, data, key=key)
    assert len(msgs) == len(expected)
    for m, want in zip(msgs, expected):
        assert m.get_signed() and m.get_link_id() == 5
        assert_fields_equal(want["type"], want["fields"], m.to_dict())
    assert mav.signing.goodsig_count == len(expected)
    assert mav.signing.badsig_count == 0


def test_pymavlink_rejects_rust_frames_signed_with_another_key(hmaac, frames_bin, tmp_path, key_file):
    _, path = key_file
    data, _ = rust_frames(frames_bin, tmp_path, "--key-file", path)
    mav = hmaac.MAVLink(Sink())
    mav.signing.secret_key = key_bytes(2)
    mav.robust_parsing = True
    msgs = mav.parse_buffer(data) or []
    assert all(m.get_type() == "BAD_DATA" for m in msgs)
    assert mav.signing.goodsig_count == 0 and mav.signing.badsig_count > 0


# ----- pymavlink -> Rust -----

def rust_decode(frames_bin, tmp_path, data, *extra):
    path = tmp_path / "py.bin"
    path.write_bytes(data)
    lines = run_tool(frames_bin, "decode", *extra, path)
    return lines[:-1], lines[-1]["stats"]


def test_pymavlink_frames_decode_in_rust(hmaac, frames_bin, tmp_path):
    data, sent = python_frames(hmaac, 140)
    decoded, stats = rust_decode(frames_bin, tmp_path, data)
    assert stats["frames"] == 140 and stats["bad_crc"] == 0 and stats["parse_errors"] == 0
    assert len(decoded) == len(sent)
    for got, (name, fields) in zip(decoded, sent):
        assert "rejected" not in got, got
        assert got["type"] == name
        assert (got["src_system"], got["src_component"]) == (7, 191)
        assert_fields_equal(name, fields, got["fields"])


def test_signed_pymavlink_frames_verify_in_rust(hmaac, frames_bin, tmp_path, key_file):
    key, path = key_file
    data, sent = python_frames(hmaac, 60, key=key, link_id=9)
    decoded, stats = rust_decode(frames_bin, tmp_path, data, "--key-file", path)
    assert stats["frames"] == 60
    assert stats["unsigned"] == stats["forged"] == stats["replayed"] == 0
    for got, (name, fields) in zip(decoded, sent):
        assert got["signed"] and got["link_id"] == 9
        assert_fields_equal(name, fields, got["fields"])


def test_rust_counts_unsigned_forged_and_replayed_pymavlink_frames(hmaac, frames_bin, tmp_path, key_file):
    key, path = key_file
    unsigned, _ = python_frames(hmaac, 10)
    forged, _ = python_frames(hmaac, 10, key=key_bytes(2))
    good, _ = python_frames(hmaac, 10, key=key)
    replayed = good  # the same signed frames a second time
    decoded, stats = rust_decode(frames_bin, tmp_path, unsigned + forged + good + replayed, "--key-file", path)
    assert (stats["unsigned"], stats["forged"], stats["replayed"], stats["frames"]) == (10, 10, 10, 10)
    assert sum(1 for d in decoded if "rejected" in d) == 30
