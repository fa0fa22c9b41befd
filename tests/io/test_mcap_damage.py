"""Damaged and hostile MCAP files: fuzzed mutations, CRC failures, caps, recovery after a cut.

Every input must end in the data read, with problems naming the file and what
was lost, or an ``InputError`` naming the file; never another exception.
The corpus (``tests/io/corpus``) holds files that once broke the reader.
"""

from __future__ import annotations

import io
import json
import struct
import zlib
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import zstandard
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st
from mcap.reader import make_reader
from mcap_ros2.writer import Writer as Ros2Writer

from gins.errors import InputError
from gins.io import Log, mcap_file, read_log, write_log
from gins.io.mcap_log import write_mcap
from gins.io.ros2_msgs import schema_text
from tests.conftest import T0, make_log

CORPUS = Path(__file__).parent / "corpus"


def _n(lg: Log) -> int:
    return sum(len(df) for df in lg.streams.values())


def _same(a: Log, b: Log) -> bool:
    if set(a.streams) != set(b.streams):
        return False
    for s in a.streams:
        x, y = a[s], b[s]
        if list(x.columns) != list(y.columns) or len(x) != len(y):
            return False
        for c in x.columns:
            u, v = x[c].to_numpy(), y[c].to_numpy()
            if u.dtype.kind == "f":
                u, v = u.view(np.int64), v.view(np.int64)
            if not np.array_equal(u, v):
                return False
    return True


def _records(data: bytes) -> list[tuple[int, int, int]]:
    """(offset, opcode, length) of the top-level records of an intact file (test's own walk)."""
    out, pos = [], 8
    while pos + 9 <= len(data) - 8:
        op, ln = struct.unpack_from("<BQ", data, pos)
        out.append((pos, op, ln))
        pos += 9 + ln
    return out


def _foreign(path: Path, n: int = 40) -> None:
    """Interleaved IMU and magnetometer messages written by mcap-ros2-support (zstd, small chunks)."""
    with open(path, "wb") as f:
        w = Ros2Writer(f, chunk_size=2048)
        imu = w.register_msgdef("sensor_msgs/msg/Imu", schema_text("sensor_msgs/msg/Imu"))
        mag = w.register_msgdef("sensor_msgs/msg/MagneticField", schema_text("sensor_msgs/msg/MagneticField"))
        for i in range(n):
            t = T0 + i * 10_000_000
            stamp = {"sec": t // 10**9, "nanosec": t % 10**9}
            w.write_message("/imu", imu, {"header": {"stamp": stamp, "frame_id": "imu"},
                                          "angular_velocity": {"x": i * 0.1, "y": 0.0, "z": 1.0}},
                            log_time=t, publish_time=t, sequence=i)
            w.write_message("/mag", mag, {"header": {"stamp": stamp, "frame_id": "mag"},
                                          "magnetic_field": {"x": 2e-5, "y": -i * 1e-7, "z": 4e-5}},
                            log_time=t, publish_time=t, sequence=i)
        w.finish()


@pytest.fixture(scope="module")
def bases(tmp_path_factory) -> dict[str, tuple[bytes, Log]]:
    """Intact files to damage: gins-written (small chunks, zstd and uncompressed) and foreign."""
    d = tmp_path_factory.mktemp("bases")
    out = {}
    lg = make_log(60)
    for comp in ("zstd", ""):
        p = d / f"gins-{comp or 'none'}.mcap"
        with open(p, "wb") as f:
            write_mcap(lg, f, compression=comp, chunk_bytes=4096)
        out[p.stem] = (p.read_bytes(), read_log(p, warn=False))
    p = d / "foreign.mcap"
    _foreign(p)
    out["foreign"] = (p.read_bytes(), read_log(p, warn=False))
    for _, (_, back) in out.items():
        assert not back.problems
    return out


def _check_outcome(path: Path, original: Log | None) -> Log | None:
    """The reading contract; returns the log read (None after an InputError)."""
    try:
        lg = read_log(path, warn=False, ignore_crc=False)   # whatever an earlier command's flag was
    except InputError as exc:
        assert str(exc).startswith(str(path))
        assert "\n" not in str(exc)
        return None
    for p in lg.problems:
        assert p.startswith(str(path)), p
    if original is not None and not _same(lg, original):
        assert lg.problems, "data differ from the intact file's but nothing was said"
    return lg


# ------------------------------------------------------------------ fuzzing
_MUTATION = st.one_of(
    st.tuples(st.just("flip"), st.integers(0, 10**9), st.integers(0, 7)),
    st.tuples(st.just("zero"), st.integers(0, 10**9), st.integers(1, 300)),
    st.tuples(st.just("splice"), st.integers(0, 10**9), st.integers(0, 10**9), st.integers(1, 300)),
    st.tuples(st.just("cut"), st.integers(0, 10**9)),
    st.tuples(st.just("length"), st.integers(0, 10**9), st.sampled_from([2**64 - 1, 2**63, 2**32, 10**9, 0, 1, 7])),
    st.tuples(st.just("opcode"), st.integers(0, 10**9), st.integers(0, 255)),
)


def _mutate(data: bytes, ops) -> bytes:
    b = bytearray(data)
    recs = _records(data)
    for op in ops:
        if not b:
            break
        kind = op[0]
        if kind == "flip":
            p = op[1] % len(b)
            b[p] ^= 1 << op[2]
        elif kind == "zero":
            p = op[1] % len(b)
            b[p : p + op[2]] = bytes(len(b[p : p + op[2]]))
        elif kind == "splice":
            p, q = op[1] % len(b), op[2] % len(data)
            b[p:p] = data[q : q + op[3]]
        elif kind == "cut":
            del b[op[1] % len(b):]
        elif kind == "length":  # a record's length field set to something absurd
            pos = recs[op[1] % len(recs)][0]
            if pos + 9 <= len(b):
                b[pos + 1 : pos + 9] = struct.pack("<Q", op[2])
        elif kind == "opcode":  # a record given another (or an unknown) opcode
            pos = recs[op[1] % len(recs)][0]
            if pos < len(b):
                b[pos] = op[2]
    return bytes(b)


@settings(max_examples=250, deadline=None, database=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(name=st.sampled_from(["gins-zstd", "gins-none", "foreign"]), ops=st.lists(_MUTATION, min_size=1, max_size=4))
@example(name="foreign", ops=[("zero", 73, 44)])   # a chunk header zeroed (its CRC field too): 3 messages lost unsaid
def test_fuzzed_mutations_read_or_refused(tmp_path, bases, name, ops):
    data, original = bases[name]
    p = tmp_path / "m.mcap"
    p.write_bytes(_mutate(data, ops))
    _check_outcome(p, original)


@settings(max_examples=100, deadline=None, database=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.lists(st.tuples(st.integers(0, 255), st.binary(max_size=64)), max_size=12), st.booleans())
def test_fuzzed_random_records(tmp_path, recs, with_header):
    """Files made of random records (any opcode, random bodies) after the magic."""
    body = b"".join(struct.pack("<BQ", op, len(b)) + b for op, b in recs)
    head = mcap_file.MAGIC + (struct.pack("<BQ", 1, 8) + struct.pack("<I", 0) * 2 if with_header else b"")
    p = tmp_path / "r.mcap"
    p.write_bytes(head + body + mcap_file.MAGIC)
    lg = _check_outcome(p, None)
    assert lg is None or _n(lg) == 0  # no channel can be both declared and valid by chance here


@pytest.mark.parametrize("path", sorted(CORPUS.glob("*.mcap")), ids=lambda p: p.name)
def test_corpus(path, tmp_path, run):
    """Files that once broke the reader (BufferError, IndexError): the CLI answers cleanly."""
    code, out, err = run("info", path)
    assert code in (0, 2), err
    assert "Traceback" not in err and "internal error" not in err
    lines = err.strip().splitlines()
    if code == 2:
        assert len(lines) == 1 and lines[0].startswith(f"gins: error: {path}")
    else:
        assert all(ln.startswith("gins: warning: ") for ln in lines), err
        code, _, err = run("convert", path, tmp_path / "out.mcap")
        assert code in (0, 2) and "internal error" not in err, err


# ------------------------------------------------------------------- CRCs
def _uncompressed_file(tmp_path) -> tuple[Path, Log, bytes]:
    lg = make_log(60)
    p = tmp_path / "plain.mcap"
    with open(p, "wb") as f:
        write_mcap(lg, f, compression="", chunk_bytes=4096)
    return p, read_log(p, warn=False), p.read_bytes()


def _chunks(data: bytes):
    with io.BytesIO(data) as f:
        return sorted(make_reader(f).get_summary().chunk_indexes, key=lambda c: c.chunk_start_offset)


def _messages_in_chunk(data: bytes, ci) -> int:
    """Messages of a chunk, from its message indexes (16 bytes an entry)."""
    n = 0
    for off in ci.message_index_offsets.values():
        n += struct.unpack_from("<I", data, off + 9 + 2)[0] // 16
    return n


@pytest.mark.parametrize("linear", [False, True], ids=["indexed", "linear"])
def test_chunk_crc_failure_drops_chunk_unless_ignored(tmp_path, linear):
    p, lg, data = _uncompressed_file(tmp_path)
    ci = _chunks(data)[2]
    lost = _messages_in_chunk(data, ci)
    b = bytearray(data)
    b[ci.chunk_start_offset + ci.chunk_length - 5] ^= 0x40  # a payload byte of the chunk's last message
    if linear:
        b[-8:] = b"\0" * 8  # no trailing magic: no summary, the records are walked
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(b))
    got = read_log(bad, warn=False)
    assert _n(got) == _n(lg) - lost
    assert any("fails its CRC" in q and f"{lost} messages dropped" in q for q in got.problems), got.problems
    assert any(f"{lost} messages lost in all" in q for q in got.problems)
    forced = read_log(bad, warn=False, ignore_crc=True)
    assert _n(forced) == _n(lg)
    assert any("read anyway" in q for q in forced.problems)


def test_data_section_crc_checked(tmp_path):
    p, lg, data = _uncompressed_file(tmp_path)
    schema_pos = next(pos for pos, op, _ in _records(data) if op == mcap_file.OP_SCHEMA)
    b = bytearray(data)
    b[schema_pos + 9 + 2 + 4] ^= 1  # a letter of the first schema's name (the summary has its own copy)
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(b))
    got = read_log(bad, warn=False)
    assert _same(got, lg)
    assert any("data section fails its CRC" in q for q in got.problems)


def test_summary_crc_checked(tmp_path):
    p, lg, data = _uncompressed_file(tmp_path)
    summary_start = struct.unpack_from("<Q", data, len(data) - 8 - 20)[0]
    b = bytearray(data)
    b[summary_start + 20] ^= 1
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(b))
    got = read_log(bad, warn=False)
    assert _same(got, lg)  # read record by record instead
    assert any("summary section fails its CRC" in q for q in got.problems)


# ------------------------------------------------------ sizes and lengths
def test_decompressed_size_cap(tmp_path, monkeypatch):
    p, lg, data = _uncompressed_file(tmp_path)
    monkeypatch.setattr(mcap_file, "MAX_CHUNK_BYTES", 1000)
    with pytest.raises(InputError, match=r"no message could be read: the chunk at byte \d+ .* claims \d+ bytes "
                                         r"uncompressed, more than gins accepts \(1000\)"):
        read_log(p, warn=False)
    monkeypatch.setattr(mcap_file, "MAX_CHUNK_BYTES", 3000)   # the smallest chunks fit
    got = read_log(p, warn=False)
    assert 0 < _n(got) < _n(lg)
    assert any("more than gins accepts (3000)" in q for q in got.problems)
    assert any(f"{_n(lg) - _n(got)} messages lost in all" in q for q in got.problems)


def _one_chunk_file(comp: str, chunk_data: bytes, usize: int) -> bytes:
    """A file of one channel and one chunk with the given (possibly lying) sizes; no summary."""
    from mcap import records as mr
    from mcap.data_stream import RecordBuilder

    b = RecordBuilder()
    mr.Header(profile="ros2", library="test").write(b)
    mr.Schema(id=1, name="sensor_msgs/msg/MagneticField", encoding="ros2msg",
              data=schema_text("sensor_msgs/msg/MagneticField").encode()).write(b)
    mr.Channel(id=1, topic="/mag", message_encoding="cdr", metadata={}, schema_id=1).write(b)
    body = (struct.pack("<QQQI", T0, T0, usize, 0) + struct.pack("<I", len(comp)) + comp.encode()
            + struct.pack("<Q", len(chunk_data)) + chunk_data)
    return mcap_file.MAGIC + b.end() + struct.pack("<BQ", mcap_file.OP_CHUNK, len(body)) + body


def test_decompression_bomb_refused(tmp_path):
    bomb = zstandard.ZstdCompressor().compress(bytes(64 << 20))  # 64 MiB of zeros in a few kB
    assert len(bomb) < 10_000
    p = tmp_path / "bomb.mcap"
    p.write_bytes(_one_chunk_file("zstd", bomb, 1000))  # header: 1000 bytes
    with pytest.raises(InputError, match="no message could be read: .* decompresses to more bytes than its header"):
        read_log(p, warn=False)
    p.write_bytes(_one_chunk_file("zstd", bomb, 2**40))  # header: 1 TiB
    with pytest.raises(InputError, match="more than gins accepts"):
        read_log(p, warn=False)
    # a frame without its content size, decompressing past the header's size
    cctx = zstandard.ZstdCompressor(write_content_size=False)
    p.write_bytes(_one_chunk_file("zstd", cctx.compress(bytes(1 << 20)), 1000))
    with pytest.raises(InputError, match="no message could be read: .*(does not decompress|decompresses to)"):
        read_log(p, warn=False)


def test_unknown_compression_and_lying_sizes(tmp_path):
    p = tmp_path / "x.mcap"
    p.write_bytes(_one_chunk_file("brotli", b"abc", 3))
    with pytest.raises(InputError, match="no message could be read: .* compression 'brotli'"):
        read_log(p, warn=False)
    p.write_bytes(_one_chunk_file("", b"abc", 10))  # header says 10, holds 3
    with pytest.raises(InputError, match="decompresses to 3 bytes, not the 10"):
        read_log(p, warn=False)


@pytest.mark.parametrize("value", [2**64 - 1, 2**40, 10**6])
def test_huge_length_fields(tmp_path, value):
    p, lg, data = _uncompressed_file(tmp_path)
    for pos, op, _ in _records(data)[:6]:
        b = bytearray(data)
        b[pos + 1 : pos + 9] = struct.pack("<Q", value)
        bad = tmp_path / "bad.mcap"
        bad.write_bytes(bytes(b))
        got = _check_outcome(bad, lg)
        assert got is not None
        if op == mcap_file.OP_CHUNK:  # the summary's chunk index skips the damaged record's neighbours
            assert _n(got) > 0


def test_lost_time_span_named(tmp_path):
    p, lg, data = _uncompressed_file(tmp_path)
    ci = _chunks(data)[1]
    b = bytearray(data)
    b[ci.chunk_start_offset] = 0x55  # the chunk index now points at an unknown record
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(b))
    got = read_log(bad, warn=False)
    lost = _messages_in_chunk(data, ci)
    assert _n(got) == _n(lg) - lost
    want = mcap_file.when(ci.message_start_time)
    assert any(want in q and f"{lost} messages" in q for q in got.problems), got.problems


# ------------------------------------------------------------- recovery
def _prefix_messages(data: bytes, cut: int, chunks) -> int:
    """Messages a reader can recover from ``data[:cut]`` (computed here independently):
    every chunk that ends before the cut, and the whole messages decompressible from the
    chunk the cut falls in."""
    n = 0
    for ci in chunks:
        end = ci.chunk_start_offset + ci.chunk_length
        if end <= cut:
            n += _messages_in_chunk(data, ci)
        elif ci.chunk_start_offset < cut:
            body = ci.chunk_start_offset + 9
            hdr = 8 + 8 + 8 + 4 + 4 + 4 + 8
            if cut < body + hdr:
                continue
            comp = data[body + hdr : cut]
            try:
                out = zstandard.ZstdDecompressor().decompressobj().decompress(comp)
            except zstandard.ZstdError:
                out = b""
            pos = 0
            while pos + 9 <= len(out):
                ln = struct.unpack_from("<Q", out, pos + 1)[0]
                if pos + 9 + ln > len(out):
                    break
                n += 1
                pos += 9 + ln
    return n


def test_cut_at_100_random_points(tmp_path):
    rng = np.random.default_rng(15)
    n = 3000
    t = T0 + np.arange(n, dtype=np.int64) * 10_000_000
    lg = Log()
    lg.add("imu", pd.DataFrame({"t": t, **{c: rng.standard_normal(n) for c in
                                            ["gyro_x", "gyro_y", "gyro_z", "accel_x", "accel_y", "accel_z"]}}))
    lg.add("mag", pd.DataFrame({"t": t[::3], **{c: rng.standard_normal(n // 3) for c in ["mag_x", "mag_y", "mag_z"]}}))
    full = tmp_path / "full.mcap"
    with open(full, "wb") as f:
        write_mcap(lg, f, chunk_bytes=16384)
    data = full.read_bytes()
    chunks = _chunks(data)
    assert len(chunks) > 30
    data_end = struct.unpack_from("<Q", data, len(data) - 8 - 20)[0] - 13
    cut = tmp_path / "cut.mcap"
    for c in sorted(rng.integers(9, len(data), 100).tolist()):
        cut.write_bytes(data[:c])
        got = read_log(cut, warn=False)
        assert _n(got) == _prefix_messages(data, c, chunks), c
        for s in got.streams:  # what is recovered is the original's first rows
            k = len(got[s])
            assert np.array_equal(got[s]["t"].to_numpy(), lg[s]["t"].to_numpy()[:k])
            assert np.array_equal(got[s].iloc[:, 1].to_numpy(), lg[s].iloc[:, 1].to_numpy()[:k])
        if c < data_end:  # cut in the data section: said, with the bytes lost
            assert any("truncated" in q and "bytes lost" in q for q in got.problems), (c, got.problems)
        else:  # cut in the summary: every message, and said
            assert _n(got) == _n(lg) and any("without its footer" in q for q in got.problems)


def test_index_cut_after_chunk_does_not_lose_channels(tmp_path):
    """A file cut inside the message indexes after a chunk: the chunk is walked, all channels kept."""
    lg = make_log(60)
    full = tmp_path / "full.mcap"
    with open(full, "wb") as f:
        write_mcap(lg, f, chunk_bytes=1 << 20)  # one chunk, 8 message indexes after it
    data = full.read_bytes()
    ci = _chunks(data)[0]
    first_mi = min(ci.message_index_offsets.values())
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: first_mi + ci.message_index_length // 2])
    got = read_log(cut, warn=False)
    assert _n(got) == _n(lg)


def test_written_crcs_match_official_computation(tmp_path):
    """Our writer's data-section CRC equals zlib over the bytes before the data end (independent check)."""
    p = tmp_path / "x.mcap"
    write_log(make_log(30), p)
    data = p.read_bytes()
    summary_start = struct.unpack_from("<Q", data, len(data) - 8 - 20)[0]
    de = summary_start - 13
    assert data[de] == mcap_file.OP_DATA_END
    assert struct.unpack_from("<I", data, de + 9)[0] == zlib.crc32(data[:de])


@pytest.mark.parametrize("name, says", [
    ("bomb-zero-records.mcap", "decompression bomb"),
    ("bomb-messages.mcap", "decompression bomb"),
    ("summary-chunk-index-x200.mcap", "repeat or overlap"),
])
def test_amplification_refused(name, says):
    """A small file that decompresses to the cap, or a summary listing one chunk 200 times, once cost
    tens of seconds and gigabytes: refused or read once, with a warning saying why (the bombs hold
    no other message: an error naming the bomb)."""
    if name.startswith("bomb"):
        with pytest.raises(InputError, match=f"no message could be read: .*{says}"):
            read_log(CORPUS / name, warn=False)
        return
    lg = read_log(CORPUS / name, warn=False)
    assert any(says in p for p in lg.problems), lg.problems
    for df in lg.streams.values():   # nothing read twice
        assert not df["t"].duplicated().any()


def test_lost_chunk_counted_without_a_summary(tmp_path):
    """A chunk that no longer decompresses, in a file whose footer is gone (so no summary): its
    messages are counted from the message indexes that follow it, and the footer warning does not
    claim that nothing was lost."""
    src = Path(__file__).resolve().parents[2] / "sample_logs" / "glider-sawtooth.mcap"
    data = bytearray(src.read_bytes())
    with open(src, "rb") as f:
        chunks = sorted(make_reader(f).get_summary().chunk_indexes, key=lambda c: c.chunk_start_offset)
    c = chunks[len(chunks) // 2]
    d0 = data.index(b"zstd", c.chunk_start_offset) + 4 + 8   # the compression name, then the compressed size
    data[d0:d0 + 16] = bytes(16)                        # the zstd frame header: no longer decompresses
    data[-8:] = bytes(8)                                # the footer magic: the summary cannot be found
    p = tmp_path / "damaged.mcap"
    p.write_bytes(bytes(data))
    whole, damaged = read_log(src, warn=False), read_log(p, warn=False)
    lost = _n(whole) - _n(damaged)
    assert lost > 0
    assert any(f"its {lost} messages lost" in q for q in damaged.problems), damaged.problems
    assert not any("no messages lost" in q for q in damaged.problems)


def test_ignore_crc_on_every_command_reading_logs(tmp_path, run):
    """--ignore-crc is taken by every command that reads a log, and holds for that command only."""
    import click

    from gins.cli.main import cli

    p, lg, data = _uncompressed_file(tmp_path)
    ci = _chunks(data)[2]
    b = bytearray(data)
    b[ci.chunk_start_offset + ci.chunk_length - 5] ^= 0x40
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(b))
    code, out, err = run("info", bad, "--ignore-crc", "--json")
    assert code == 0, err
    assert sum(s["count"] for s in json.loads(out)["streams"].values()) == _n(lg)
    code, out, err = run("info", bad, "--json")  # the flag of the previous command does not linger
    assert sum(s["count"] for s in json.loads(out)["streams"].values()) < _n(lg)
    code, _, err = run("convert", bad, tmp_path / "all.mcap", "--ignore-crc")
    assert code == 0, err
    assert _n(read_log(tmp_path / "all.mcap", warn=False)) == _n(lg)
    # nor does it linger for library reads later in the process (it once did: a later test's
    # read_log then returned a message of a chunk failing its CRC, in whichever xdist worker ran both)
    assert _n(read_log(bad, warn=False)) == _n(lg) - _messages_in_chunk(data, ci)
    code, _, err = run("convert", tmp_path / "missing.mcap", tmp_path / "x.mcap", "--ignore-crc")   # an error
    assert code == 2, err
    assert _n(read_log(bad, warn=False)) == _n(lg) - _messages_in_chunk(data, ci)

    def opts(cmd):
        return [o for prm in cmd.params for o in getattr(prm, "opts", [])]

    for name in ("align", "process", "report", "pipeline", "info", "convert"):
        assert "--ignore-crc" in opts(cli.get_command(click.Context(cli), name)), name
    cal = cli.get_command(click.Context(cli), "calibrate")
    for name in cal.list_commands(click.Context(cal)):
        sub = cal.get_command(click.Context(cal), name)
        if any(getattr(prm, "name", "") == "topics" for prm in sub.params):
            assert "--ignore-crc" in opts(sub), name


# ------------------------------------------------ a damaged record length
def _linear_file(tmp_path, n: int = 400) -> tuple[Log, bytearray, list]:
    """A gins file of small zstd chunks, its bytes, its chunk indexes; the footer's magic is then
    zeroed by the tests, so that the summary cannot be found and the records are walked."""
    lg = make_log(n)
    p = tmp_path / "intact.mcap"
    with open(p, "wb") as f:
        write_mcap(lg, f, compression="zstd", chunk_bytes=4096)
    data = p.read_bytes()
    return read_log(p, warn=False), bytearray(data), _chunks(data)


@pytest.mark.parametrize("value", [2**62, 2**40, 10**9])
@pytest.mark.parametrize("payload", ["intact", "damaged"])
def test_damaged_chunk_length_resyncs_at_next_chunk(tmp_path, value, payload):
    """A chunk in the middle of a file without a summary has a record length past the end of the
    file: the reader scans on to the next chunk, reads every message of every chunk after it, and
    says which bytes it skipped; the damaged chunk's messages are read from its decodable prefix
    (all of them when only its length is damaged), or, when its payload is damaged too, counted as
    lost from the message indexes that follow it."""
    whole, data, chunks = _linear_file(tmp_path)
    k = len(chunks) // 2
    c, nxt = chunks[k], chunks[k + 1]
    in_chunk = _messages_in_chunk(bytes(data), c)
    data[c.chunk_start_offset + 1 : c.chunk_start_offset + 9] = struct.pack("<Q", value)
    if payload == "damaged":
        d0 = data.index(b"zstd", c.chunk_start_offset) + 4 + 8
        data[d0:d0 + 16] = bytes(16)   # the zstd frame header: no longer decompresses
    data[-8:] = bytes(8)
    p = tmp_path / "damaged.mcap"
    p.write_bytes(bytes(data))
    got = _check_outcome(p, whole)
    skipped = nxt.chunk_start_offset - c.chunk_start_offset
    # the time span, from the neighbours (the file's messages are in log-time order)
    span = (f"(messages between {mcap_file.when(chunks[k - 1].message_end_time)} and "
            f"{mcap_file.when(nxt.message_start_time)})")
    said = [q for q in got.problems if f"bytes {c.chunk_start_offset} to {nxt.chunk_start_offset} ({skipped} bytes) "
            f"skipped to the next chunk {span}" in q]
    assert len(said) == 1, got.problems
    if payload == "intact":
        assert _same(got, whole)
        assert f"of the damaged chunk's {in_chunk} messages {in_chunk} read, 0 lost" in said[0]
    else:
        assert _n(got) == _n(whole) - in_chunk
        assert f"of the damaged chunk's {in_chunk} messages 0 read, {in_chunk} lost" in said[0]
        assert any(f"{in_chunk} messages lost in all, {_n(got)} read" in q for q in got.problems)
        later = [df["t"].to_numpy() for df in whole.streams.values()]
        after = sum(int((t > c.message_end_time).sum()) for t in later)
        back = sum(int((df["t"].to_numpy() > c.message_end_time).sum()) for df in got.streams.values())
        assert after > 0 and back == after   # every message of every chunk after the damaged one


@pytest.fixture(scope="module")
def linear_bases(tmp_path_factory):
    """A gins file (zstd chunks of 4 KiB) and one written by mcap-ros2-support (chunks of 2 KiB,
    IMU and magnetometer interleaved), each with its chunk indexes and the log read intact."""
    d = tmp_path_factory.mktemp("linear")
    out = {}
    with open(d / "gins.mcap", "wb") as f:
        write_mcap(make_log(400), f, compression="zstd", chunk_bytes=4096)
    _foreign(d / "foreign.mcap", n=300)
    for name in ("gins", "foreign"):
        data = (d / f"{name}.mcap").read_bytes()
        out[name] = (read_log(d / f"{name}.mcap", warn=False), data, _chunks(data))
    return out


@settings(max_examples=60, deadline=None, database=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(name=st.sampled_from(["gins", "foreign"]), k=st.integers(0, 10**6), value=st.integers(0, 2**64 - 1),
       flip=st.integers(0, 10**6))
@example(name="foreign", k=516586, value=0, flip=1024)   # failed when an earlier command's --ignore-crc lingered
def test_fuzzed_chunk_length_keeps_later_chunks(tmp_path, linear_bases, name, k, value, flip):
    """Any record length past the end of the file, on any chunk of a file without a summary, with
    or without a flipped byte in that chunk: every message after the chunk is still read."""
    whole, data, chunks = linear_bases[name]
    c = chunks[k % len(chunks)]
    b = bytearray(data)
    if value <= len(b):
        value += len(b)
    b[c.chunk_start_offset + 1 : c.chunk_start_offset + 9] = struct.pack("<Q", value)
    at = c.chunk_start_offset + 9 + flip % (c.chunk_length - 9)
    b[at] ^= 0xFF
    b[-8:] = bytes(8)
    p = tmp_path / "damaged.mcap"
    p.write_bytes(bytes(b))
    got = _check_outcome(p, whole)
    for s, df in got.streams.items():   # nothing but intact messages: a chunk failing its CRC gives none
        assert np.isin(df["t"].to_numpy(), whole[s]["t"].to_numpy()).all(), s
    for s, df in whole.streams.items():
        later = df["t"].to_numpy() > c.message_end_time
        assert s in got.streams or not later.any()
        if later.any():
            t = got[s]["t"].to_numpy()
            assert np.array_equal(t[t > c.message_end_time], df["t"].to_numpy()[later])


def _first_chunk_lost(tmp_path, linear_bases):
    """The foreign file with its first chunk (which declares the channels) lost and its footer gone:
    (whole, data, chunks, the lost chunk, the damaged file's path)."""
    whole, data, chunks = linear_bases["foreign"]
    c = chunks[0]
    b = bytearray(data)
    b[c.chunk_start_offset + 1 : c.chunk_start_offset + 9] = struct.pack("<Q", 2**60)
    b[c.chunk_start_offset + 60] ^= 0xFF
    b[-8:] = bytes(8)
    p = tmp_path / "damaged.mcap"
    p.write_bytes(bytes(b))
    return whole, data, chunks, c, p


def test_convert_of_late_channels_is_whole(tmp_path, linear_bases, caplog):
    """The file above hands its messages on late (after later ones, in file order only once whole):
    gins convert converts it whole, as before, and says so at information level."""
    import gins.io.convert as conv

    p = _first_chunk_lost(tmp_path, linear_bases)[-1]
    with caplog.at_level("INFO", logger="gins.io.convert"):
        _, counts = conv.convert_log(p, tmp_path / "a.mcap")
    assert "converted whole" in caplog.text and sum(counts.values()) > 0
    conv.convert_whole(p, tmp_path / "b.mcap")
    assert (tmp_path / "a.mcap").read_bytes() == (tmp_path / "b.mcap").read_bytes()


def test_channels_declared_in_a_lost_chunk_come_from_the_summary(tmp_path, linear_bases):
    """A file written by mcap's writer declares its channels in the first chunk: with that chunk
    lost (damaged length and payload) and the footer gone, the summary after the data end still
    declares them, and every later message is read (in file order); a stream hands them on late,
    and says so."""
    from gins.io.mcap_log import stream_mcap

    whole, data, chunks, c, p = _first_chunk_lost(tmp_path, linear_bases)
    got = _check_outcome(p, whole)
    lost = _messages_in_chunk(data, c)
    assert _n(got) == _n(whole) - lost and lost > 0
    assert not any("no Channel record declares" in q for q in got.problems)
    for s in whole.streams:
        assert (np.diff(got[s]["t"].to_numpy()) > 0).all()
    assert stream_mcap(p, lambda s, df: None).late == _n(got)
    from gins.io.spill import Scratch
    from gins.nav.inputs import from_mcap

    with Scratch(tmp_path / "sc") as sc:
        assert from_mcap(p, sc) is None   # gins process reads such a file whole instead


def test_damaged_index_length_resyncs(tmp_path):
    """A message index (not a chunk) with a damaged length: nothing but the index is lost."""
    whole, data, chunks = _linear_file(tmp_path)
    c = chunks[3]
    off = min(c.message_index_offsets.values())
    data[off + 1 : off + 9] = struct.pack("<Q", 2**50)
    data[-8:] = bytes(8)
    p = tmp_path / "damaged.mcap"
    p.write_bytes(bytes(data))
    got = _check_outcome(p, whole)
    assert _same(got, whole)
    assert any(f"the record at byte {off} (opcode 0x07)" in q and "no chunk lost" in q for q in got.problems)


def test_no_chunk_after_a_damaged_length_is_a_cut(tmp_path):
    """With no plausible chunk after the damaged record the file reads as cut there."""
    whole, data, chunks = _linear_file(tmp_path)
    c = chunks[-1]
    data[c.chunk_start_offset + 1 : c.chunk_start_offset + 9] = struct.pack("<Q", 2**62)
    data[-8:] = bytes(8)
    p = tmp_path / "damaged.mcap"
    p.write_bytes(bytes(data))
    got = _check_outcome(p, whole)
    assert any("file is truncated" in q for q in got.problems)
    assert _n(got) == _n(whole)   # the last chunk's decodable prefix: all of it


# ------------------------------------------- the file is never read whole
def test_reading_holds_a_chunk_not_the_file(tmp_path):
    """Neither read_log nor stream_mcap holds the file in memory: a 48 MiB attachment (which gins
    does not read) beside a few messages costs a few MiB to read, with or without a summary."""
    import tracemalloc

    from gins.io.mcap_log import stream_mcap

    p = tmp_path / "big.mcap"
    with open(p, "wb") as f:
        w = Ros2Writer(f, chunk_size=4096)
        imu = w.register_msgdef("sensor_msgs/msg/Imu", schema_text("sensor_msgs/msg/Imu"))
        for i in range(50):
            t = T0 + i * 10_000_000
            w.write_message("/imu", imu, {"header": {"stamp": {"sec": t // 10**9, "nanosec": t % 10**9}}},
                            log_time=t, publish_time=t, sequence=i)
        w.add_attachment(T0, T0, "blob.bin", "application/octet-stream", bytes(48 << 20))
        w.finish()
    data = p.read_bytes()
    q = tmp_path / "nosummary.mcap"
    q.write_bytes(data[:-8] + bytes(8))
    del data
    for path in (p, q):
        for streamed in (False, True):
            tracemalloc.start()
            try:
                lg = stream_mcap(path, lambda s, df: None) if streamed else read_log(path, warn=False)
                _, peak = tracemalloc.get_traced_memory()
            finally:
                tracemalloc.stop()
            assert peak < 8 << 20, (path.name, peak)
            assert lg.counts["imu"] == 50 if not lg.streams else len(lg["imu"]) == 50


def test_resync_is_not_quadratic_on_fake_chunk_headers(tmp_path, monkeypatch):
    """A file without a summary whose record length is damaged, followed by a fake chunk header
    every 49 bytes, each claiming the rest of the file (a review's crafted file: 25 s for 4 MB,
    growing with the square of the size): the cheap header checks reject them all, so the
    candidates read stay few whatever the count."""
    import struct

    from gins.io import mcap_file

    src = (Path(__file__).resolve().parents[2] / "sample_logs" / "trolley-rect.mcap").read_bytes()
    _, ln = struct.unpack_from("<BQ", src, 8)
    out = bytearray(src[:8 + 9 + ln]) + struct.pack("<BQ", 0x01, 2**60)
    n = 5000
    start = len(out)
    for i in range(n):
        csize = max(start + n * 49 + 8 - (start + i * 49) - 9 - 50, 0)
        out += struct.pack("<BQQQQIIQ", 0x06, csize + 40, 0, 1, 1000, 0, 0, csize)
    out += src[:8]
    (tmp_path / "fake.mcap").write_bytes(bytes(out))
    calls = []
    orig = mcap_file.McapReader._plausible_chunk
    monkeypatch.setattr(mcap_file.McapReader, "_plausible_chunk",
                        lambda self, pos: calls.append(pos) or orig(self, pos))
    with pytest.raises(InputError, match="no message could be read: the file is truncated: the record at byte 39"):
        read_log(tmp_path / "fake.mcap")
    assert len(calls) < 10, len(calls)            # was one read per fake header (5,000)


# ------------------------------------------------ read once, warn once
PROFILE = Path(__file__).resolve().parents[2] / "calibration" / "estimated.toml"


def _count_reads(monkeypatch) -> list[bool]:
    """Each McapReader.read from now on, by its ignore_crc."""
    reads: list[bool] = []
    orig = mcap_file.McapReader.read
    monkeypatch.setattr(mcap_file.McapReader, "read",
                        lambda self, *a, **k: reads.append(self.ignore_crc) or orig(self, *a, **k))
    return reads


def _process_warns_once(run, p: Path, out: Path) -> None:
    """gins process on p succeeds, says the CRC failure, and says each problem once."""
    code, _, err = run("process", p, "-p", PROFILE, "-o", out, "--filter", "ekf")
    assert code == 0, err
    warned = [ln for ln in err.splitlines() if ln.startswith("gins: warning: ") and str(p) in ln]
    assert any("fails its CRC" in ln for ln in warned), err
    assert len(warned) == len(set(warned)), err


@pytest.mark.parametrize("aligned", [False, True], ids=["unaligned", "aligned"])
def test_process_reads_a_damaged_file_once_and_warns_once(tmp_path, run, monkeypatch, aligned):
    """gins process on a damaged MCAP (a chunk failing its CRC; the unaligned one also cut after its
    data end, so without a summary) reads it once and says each problem once (it read an unaligned
    or summary-less file twice, and printed its warnings twice); --ignore-crc reaches that read."""
    from gins.align import align

    lg = make_log(600)
    imu = lg["imu"]
    imu[["gyro_x", "gyro_y", "gyro_z", "accel_x", "accel_y"]] *= 1e-3   # at rest: gravity along z
    imu["accel_z"] = 9.81 + 1e-3 * imu["accel_z"]
    if aligned:
        lg = align(lg).log
    p = tmp_path / "log.mcap"
    with open(p, "wb") as f:
        write_mcap(lg, f, compression="", chunk_bytes=4096)
    data = bytearray(p.read_bytes())
    ci = _chunks(bytes(data))[2]
    data[ci.chunk_start_offset + ci.chunk_length - 5] ^= 0x40
    if not aligned:   # cut after its data end: no summary, so whether it is aligned is not known before a read
        data = data[: struct.unpack_from("<Q", data, len(data) - 8 - 20)[0]]
    p.write_bytes(bytes(data))
    reads = _count_reads(monkeypatch)
    _process_warns_once(run, p, tmp_path / "nav")
    assert reads == [False]
    reads.clear()
    code, _, err = run("process", p, "-p", PROFILE, "-o", tmp_path / "nav2", "--filter", "ekf", "--ignore-crc")
    assert code == 0, err
    assert reads == [True]


def test_process_reads_once_a_damaged_aligned_file_whose_channel_the_summary_declares(tmp_path, run, monkeypatch):
    """An aligned file whose summary fails its CRC (read record by record) and whose magnetometer's
    Channel record is damaged: the footer still points at the summary, whose definitions declare the
    channel before its messages come, so they come in file order and gins process reads the file once
    (it was read a chunk at a time, its messages found late, then read again whole) and warns once."""
    from gins.align import align
    from gins.io.mcap_log import stream_mcap
    from gins.io.spill import Scratch
    from gins.nav.inputs import from_mcap

    lg = make_log(600)
    imu = lg["imu"]
    imu[["gyro_x", "gyro_y", "gyro_z", "accel_x", "accel_y"]] *= 1e-3   # at rest: gravity along z
    imu["accel_z"] = 9.81 + 1e-3 * imu["accel_z"]
    lg = align(lg).log
    p = tmp_path / "log.mcap"
    with open(p, "wb") as f:
        write_mcap(lg, f, compression="", chunk_bytes=4096)
    whole = read_log(p, warn=False)
    data = bytearray(p.read_bytes())
    mag_topic = next(c.topic for c in make_reader(io.BytesIO(bytes(data))).get_summary().channels.values()
                     if "mag" in c.topic)
    at = next(pos for pos, op, ln in _records(bytes(data))
              if op == mcap_file.OP_CHANNEL and mag_topic.encode() in data[pos : pos + 9 + ln])
    data[at + 9 + 4 : at + 9 + 8] = struct.pack("<I", 2**32 - 1)   # its topic's length: unreadable
    summary_start = struct.unpack_from("<Q", data, len(data) - 8 - 20)[0]
    data[summary_start + 20] ^= 0x01   # a schema's byte in the summary: its CRC fails
    p.write_bytes(bytes(data))
    got = read_log(p, warn=False)
    assert _same(got, whole)
    assert any("summary section fails its CRC" in q for q in got.problems)
    assert stream_mcap(p, lambda s, df: None).late == 0   # was every magnetometer message
    with Scratch(tmp_path / "sc") as sc:
        assert from_mcap(p, sc) is not None
    reads = _count_reads(monkeypatch)
    _process_warns_once(run, p, tmp_path / "nav")
    assert reads == [False]


# ------------------------------------- a damaged chunk length, summary intact
@pytest.mark.parametrize("value", [2**62, 10**9, 100, 0])
@pytest.mark.parametrize("payload", ["intact", "damaged"])
def test_indexed_chunk_with_damaged_length_read_by_its_index(tmp_path, value, payload):
    """A chunk whose record length is damaged in a file whose summary is intact is read with the
    length its chunk index gives (its CRC still checked): nothing lost when only the length is
    damaged, the chunk dropped when its payload is damaged too; either said at the chunk's own
    byte offset (it was said at byte 0, and the chunk lost)."""
    p, lg, data = _uncompressed_file(tmp_path)
    ci = _chunks(data)[3]
    b = bytearray(data)
    b[ci.chunk_start_offset + 1 : ci.chunk_start_offset + 9] = struct.pack("<Q", value)
    if payload == "damaged":
        b[ci.chunk_start_offset + ci.chunk_length - 5] ^= 0x40   # a payload byte of its last message
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(b))
    got = _check_outcome(bad, lg)
    assert not any("at byte 0 " in q for q in got.problems), got.problems
    span = f"{mcap_file.when(ci.message_start_time)} to {mcap_file.when(ci.message_end_time)}"
    said = [q for q in got.problems if f"the chunk at byte {ci.chunk_start_offset} ({span}) has a damaged record "
            f"length ({value} bytes); read with the {ci.chunk_length - 9} bytes its chunk index gives" in q]
    assert len(said) == 1, got.problems
    if payload == "intact":
        assert _same(got, lg)
    else:
        lost = _messages_in_chunk(data, ci)
        assert _n(got) == _n(lg) - lost
        assert any(f"the chunk at byte {ci.chunk_start_offset} (" in q and f"{lost} messages dropped" in q
                   for q in got.problems), got.problems


class _CountingFile(mcap_file._File):
    """``_File`` that counts the bytes it is asked for (the reader's work, not a clock)."""

    asked = 0

    def read(self, pos, n):
        got = super().read(pos, n)
        _CountingFile.asked += len(got)
        return got


def _written(path: Path, lg: Log, edit) -> Path:
    """``lg`` written by gins (uncompressed, 4 KiB chunks) with ``edit(writer)`` applied before the
    summary is written (its CRC then covers the edit: only the checks of the records can refuse it)."""
    import gins.io.mcap_log as ml

    class W(mcap_file.McapWriter):
        def _write_chunks(self):
            super()._write_chunks()
            edit(self)

    orig = ml.McapWriter
    try:
        ml.McapWriter = W
        with open(path, "wb") as f:
            write_mcap(lg, f, compression="", chunk_bytes=4096)
    finally:
        ml.McapWriter = orig
    return path


def _summary_with(tmp_path, name: str, n: int, change) -> Path:
    """A gins file of ``n`` messages a stream whose chunk indexes ``change(ci)`` edits."""
    return _written(tmp_path / name, make_log(n), lambda w: [change(ci) for ci in w.chunk_index])


@pytest.mark.parametrize("mil", [2**40, 0, 5])
def test_message_index_length_is_checked(tmp_path, monkeypatch, mil):
    """A summary (CRC valid) whose chunk indexes give a message index length that does not hold the
    message indexes is refused (the records are walked instead, every message read); a huge one made
    every chunk read up to the end of the file: bytes read grew with the square of the file."""
    whole = read_log(_summary_with(tmp_path, "ok.mcap", 400, lambda ci: None), warn=False)
    p = _summary_with(tmp_path, "bad.mcap", 400, lambda ci: setattr(ci, "message_index_length", mil))
    monkeypatch.setattr(mcap_file, "_File", _CountingFile)
    _CountingFile.asked = 0
    got = _check_outcome(p, whole)
    assert _same(got, whole)
    assert any(q.endswith("summary ignored, records read one by one") and "the summary's chunk indexes "
               f"{'repeat or overlap' if mil > 10**6 else 'give message indexes outside the'}" in q
               for q in got.problems), got.problems
    assert _CountingFile.asked < 3 * p.stat().st_size, (_CountingFile.asked, p.stat().st_size)


def test_undeclared_channel_loss_names_its_time_span(tmp_path):
    """Messages of a channel no Channel record declares are counted as lost with their time span
    (here all of the file's: no message could be read, an error saying which and when)."""
    from mcap import records as mr
    from mcap.data_stream import RecordBuilder

    b = RecordBuilder()
    mr.Header(profile="ros2", library="test").write(b)
    stamps = [T0 + 1_000_000_000, T0 + 1_500_000_000, T0 + 2_000_000_000]
    for i, t in enumerate(stamps):   # channel 7, declared nowhere
        mr.Message(channel_id=7, sequence=i, log_time=t, publish_time=t, data=bytes(12)).write(b)
    mr.DataEnd(data_section_crc=0).write(b)
    p = tmp_path / "undeclared.mcap"
    p.write_bytes(mcap_file.MAGIC + b.end())
    span = f"{mcap_file.when(stamps[0])} to {mcap_file.when(stamps[-1])}"
    with pytest.raises(InputError, match=f"no message could be read: 3 messages on channel 7 \\({span}\\), which no "
                                         "Channel record declares"):
        read_log(p, warn=False)


# ------------------------------------------- work grows with the file, not its square
def _hostile_fake_chunks(n: int) -> bytes:
    """A header, a record whose length is damaged, then ``n`` fake chunk headers 49 bytes apart,
    each claiming the rest of the file (no summary)."""
    src = (Path(__file__).resolve().parents[2] / "sample_logs" / "trolley-rect.mcap").read_bytes()
    _, ln = struct.unpack_from("<BQ", src, 8)
    out = bytearray(src[:8 + 9 + ln]) + struct.pack("<BQ", 0x01, 2**60)
    start = len(out)
    for i in range(n):
        csize = max(start + n * 49 + 8 - (start + i * 49) - 9 - 50, 0)
        out += struct.pack("<BQQQQIIQ", 0x06, csize + 40, 0, 1, 1000, 0, 0, csize)
    return bytes(out + src[:8])


def _intact_chunk(tmp_path) -> bytes:
    """The first chunk record of a small uncompressed gins file, with its message indexes."""
    p, _, data = _uncompressed_file(tmp_path)
    ci = _chunks(data)[0]
    return data[ci.chunk_start_offset : ci.chunk_start_offset + ci.chunk_length + ci.message_index_length]


def _hostile_index_runs(n: int, chunk: bytes, head: bytes) -> bytes:
    """A chunk whose length is damaged, followed by ``n`` message index records that end one
    byte short of the next (intact) chunk: a run that almost reaches it, from each of its records."""
    mi = struct.pack("<BQHI", mcap_file.OP_MESSAGE_INDEX, 6, 1, 0)
    return (head + struct.pack("<BQ", mcap_file.OP_CHUNK, 2**60) + bytes(40) + mi * n + b"\xff" + chunk)


def _hostile_metadata_repeats(n: int, tmp_path: Path) -> bytes:
    """A valid file whose summary (CRC valid) lists one metadata record of ~100 n bytes n times."""
    lg = make_log(20)
    lg.meta["note"] = "a" * (100 * n)

    def repeat(w):
        w.metadata_index *= n

    return _written(tmp_path / "repeats.mcap", lg, repeat).read_bytes()


@pytest.mark.parametrize("kind", ["fake-chunks", "index-runs", "metadata-repeats"])
def test_work_grows_linearly_on_hostile_files(tmp_path, monkeypatch, kind):
    """Crafted files of growing size: the reader's work (bytes read from the file, plus 64 bytes
    for each message index record parsed and each chunk candidate tried, counted, no clock) for
    each byte added stays flat as the file grows 8-fold. Quadratic paths found: the run of message
    indexes before a resync target walked again from each of its records; a metadata record
    listed n times by the summary read n times."""
    chunk = _intact_chunk(tmp_path)
    head = (Path(__file__).resolve().parents[2] / "sample_logs" / "trolley-rect.mcap").read_bytes()
    head = head[: 8 + 9 + struct.unpack_from("<Q", head, 9)[0]]
    make = {"fake-chunks": _hostile_fake_chunks,
            "index-runs": lambda n: _hostile_index_runs(n, chunk, head),
            "metadata-repeats": lambda n: _hostile_metadata_repeats(n, tmp_path)}[kind]
    parsed = []
    parse_mi = mcap_file.McapReader._parse_mi
    monkeypatch.setattr(mcap_file.McapReader, "_parse_mi", staticmethod(lambda *a: parsed.append(1) or parse_mi(*a)))
    plausible = mcap_file.McapReader._plausible_chunk
    monkeypatch.setattr(mcap_file.McapReader, "_plausible_chunk",
                        lambda self, pos: parsed.append(1) or plausible(self, pos))
    monkeypatch.setattr(mcap_file, "_File", _CountingFile)
    sizes, work = [], []
    for n in (250, 500, 1000, 2000):
        p = tmp_path / f"{kind}-{n}.mcap"
        p.write_bytes(make(n))
        _CountingFile.asked, parsed[:] = 0, []
        try:
            read_log(p, warn=False)
        except InputError:
            pass
        sizes.append(p.stat().st_size)
        work.append(_CountingFile.asked + 64 * len(parsed))
    # the work each added byte costs, from one size to the next: flat if linear (it doubles at each
    # step if quadratic); measured exactly flat (1.0, 7.3 and 1.8 units a byte; the counts are exact)
    marginal = np.diff(work) / np.diff(sizes)
    assert marginal.max() < 1.1 * marginal.min(), marginal
    assert marginal.max() < 15, marginal


def test_whole_chunk_with_damaged_sizes_still_checked_by_its_crc(tmp_path):
    """A chunk whose record length and compressed size are both damaged (no summary) is salvaged
    from its decodable bytes; when they come out whole (its full uncompressed size), its CRC is
    checked: a flipped payload byte drops it (it was returned, the flipped byte in it)."""
    p, whole, data = _uncompressed_file(tmp_path)
    c = _chunks(data)[3]
    b = bytearray(data)
    b[c.chunk_start_offset + 1 : c.chunk_start_offset + 9] = struct.pack("<Q", 2**60)   # record length
    csize_at = c.chunk_start_offset + 9 + 8 + 8 + 8 + 4 + 4   # times, sizes, CRC, an empty name
    b[csize_at : csize_at + 8] = struct.pack("<Q", 2**40)                               # compressed size
    b[c.chunk_start_offset + c.chunk_length - 5] ^= 0x40                                 # a payload byte
    b[-8:] = bytes(8)
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(b))
    lost = _messages_in_chunk(data, c)
    got = _check_outcome(bad, whole)
    assert _n(got) == _n(whole) - lost
    assert any(f"the chunk at byte {c.chunk_start_offset} (" in q and f"fails its CRC: {lost} messages dropped" in q
               for q in got.problems), got.problems
    assert _n(read_log(bad, warn=False, ignore_crc=True)) == _n(whole)
