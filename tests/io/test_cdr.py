"""Our batched CDR encoder against mcap-ros2-support's, byte for byte, and back."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from mcap_ros2._dynamic import serialize_dynamic

from gins.io import cdr
from gins.io.mcap_file import MESSAGE_HEADER_SIZE
from gins.io.mcap_log import TableCodec, codec_for_stream
from gins.io.ros2_msgs import DEFINITIONS, schema_text, short_name
from tests.conftest import make_log


def _nest(values: dict[str, np.ndarray], i: int, strings: dict[str, str]) -> dict:
    """Flat field values of message i -> the nested dict mcap_ros2 encodes."""
    out: dict = {}
    for name, arr in list(values.items()) + list(strings.items()):
        v = arr if isinstance(arr, str) else arr[i]
        v = v.tolist() if isinstance(v, np.ndarray | np.generic) else v
        node = out
        *path, leaf = name.split(".")
        for p in path:
            node = node.setdefault(p, {})
        node[leaf] = v
    return out


STANDARD = ["imu", "ahrs", "mag", "speed", "depth", "gps"]


@pytest.mark.parametrize("stream", [*STANDARD, "truth"])
@pytest.mark.parametrize("frame_id", ["", "base_link", "x" * 13])
def test_encoder_bytes_equal_mcap_ros2(stream, frame_id):
    lg = make_log(7, seed=3)
    df = lg[stream]
    codec = codec_for_stream(stream, df)
    from gins.io.mcap_log import _stamp_fields

    values = _stamp_fields(df["t"].to_numpy())
    values.update(codec.encode(df))
    strings = {"header.frame_id": frame_id}
    ours = cdr.encode(codec.fields, values, len(df), strings)
    encoders = serialize_dynamic(codec.msg_type, codec.schema())
    enc = encoders.get(codec.msg_type) or encoders[short_name(codec.msg_type)]
    for i in range(len(df)):
        theirs = bytes(enc(_nest(values, i, strings)))
        assert ours[i].tobytes() == theirs, f"{stream} message {i}"


def test_odometry_two_strings_match():
    t = "nav_msgs/msg/Odometry"
    fields = cdr.flatten(t)
    vals = {"header.stamp.sec": np.array([5, 6]), "header.stamp.nanosec": np.array([7, 8]),
            "pose.pose.position.x": np.array([1.5, -2.0]), "twist.covariance": np.arange(72.0).reshape(2, 36)}
    enc = serialize_dynamic(t, schema_text(t))[t]
    for cf in ["", "b", "base_link_long"]:
        strings = {"header.frame_id": "map", "child_frame_id": cf}
        ours = cdr.encode(fields, vals, 2, strings)
        for i in range(2):
            assert ours[i].tobytes() == bytes(enc(_nest(vals, i, strings)))


@settings(max_examples=60, deadline=None)
@given(frames=st.lists(st.text(alphabet="abcdefghij_/", max_size=20), min_size=1, max_size=12),
       seed=st.integers(0, 2**31 - 1))
def test_decode_mixed_string_lengths(frames, seed):
    """Rows of different frame_id lengths decode to the values each was encoded with."""
    rng = np.random.default_rng(seed)
    fields = cdr.flatten("sensor_msgs/msg/MagneticField")
    rows, expect = [], []
    for fid in frames:
        v = {"header.stamp.sec": rng.integers(0, 2**31, 1), "header.stamp.nanosec": rng.integers(0, 10**9, 1),
             "magnetic_field.x": rng.standard_normal(1), "magnetic_field.z": rng.standard_normal(1)}
        rows.append(cdr.encode(fields, v, 1, {"header.frame_id": fid}).tobytes())
        expect.append(v)
    width = max(len(r) for r in rows)
    for length in {len(r) for r in rows}:
        sel = [i for i, r in enumerate(rows) if len(r) == length]
        buf = np.frombuffer(b"".join(rows[i] for i in sel), np.uint8).reshape(len(sel), length)
        got, strings = cdr.decode(buf, 0, fields, ["magnetic_field.x", "magnetic_field.z", "header.stamp.sec"])
        for j, i in enumerate(sel):
            assert got["magnetic_field.x"][j] == expect[i]["magnetic_field.x"][0]
            assert got["magnetic_field.z"][j] == expect[i]["magnetic_field.z"][0]
            assert got["header.stamp.sec"][j] == expect[i]["header.stamp.sec"][0]
        assert strings["header.frame_id"] == frames[sel[0]]
    assert width >= 4


def test_layout_alignment_independent():
    """Offsets from our layout against a hand computation for NavSatFix."""
    offs, size = cdr.layout(cdr.flatten("sensor_msgs/msg/NavSatFix"), (4,))  # frame_id "gps"
    # encap 4 | sec 4 | nsec 4 | len 4 | 'gps\0' 4 -> 20 | status int8 @20 | service u16 @22
    assert offs["status.status"] == 20 and offs["status.service"] == 22
    assert offs["latitude"] == 4 + 24  # aligned to 8 from the end of the encapsulation header
    assert offs["position_covariance_type"] == 4 + 24 + 24 + 72
    assert size == offs["position_covariance_type"] + 1


def test_generic_codec_refuses_bad_column():
    import pandas as pd

    from gins.errors import InputError

    with pytest.raises(InputError):
        TableCodec("x", {"Bad Name": np.dtype("float64")})
    with pytest.raises(InputError):
        codec_for_stream("x", pd.DataFrame({"t": [1], "s": ["text"]}))


def test_definitions_parse():
    for name in DEFINITIONS:
        cdr.flatten(name)
    assert MESSAGE_HEADER_SIZE == 31
