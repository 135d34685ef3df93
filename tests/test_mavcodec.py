"""The vectorized framer gives exactly pymavlink's bytes."""

from __future__ import annotations

import itertools
import random
from typing import Any

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as M

import mavcodec.reader as reader_module
from mavcodec import Framer, FrameReader, Rows
from mavcodec.signing import Signer, SigningKey
from tests import fuzzframes
from tests.fuzzframes import RandomChooser


def test_global_position_int_matches_pymavlink_byte_for_byte() -> None:
    framer = Framer(M.MAVLink_global_position_int_message)
    rows = [
        (1234, 212500000, 816300000, 100000, 0, -2500, 1, 0, 9000),
        (0, 0, 0, 0, 0, 0, 0, 0, 0),  # all zero: MAVLink 2 keeps one payload byte
        (4294967295, -900000000, 1800000000, -5, 7, 32767, -32768, 3, 35999),
    ]
    payload = framer.empty(len(rows))
    for k, r in enumerate(rows):
        payload[k] = r
    sysids = np.array([1, 200, 254])
    seqs = np.array([0, 17, 255])
    got = framer.frame(payload, sysids, seqs)
    for k, r in enumerate(rows):
        mav = M.MAVLink(None, srcSystem=int(sysids[k]), srcComponent=1)
        mav.seq = int(seqs[k])
        want = M.MAVLink_global_position_int_message(*r).pack(mav)
        assert got[k] == want
        decoded = M.MAVLink(None).parse_buffer(got[k])
        assert decoded is not None and decoded[0].get_type() == "GLOBAL_POSITION_INT"


@pytest.mark.parametrize("rows", [1, 5, 6, 7, 64, 251])
def test_a_batch_is_framed_as_pymavlink_packs_each_row(rows: int) -> None:
    """Under ``FRAME_COMPILED_MIN`` rows in Python, from it on in one compiled call
    (``mavcodec.batch``): every row pymavlink's bytes, trailing zeros cut as it cuts
    them (none, some, all), any sequence number and system id."""
    import mavcodec.framer as framer_module

    rng = np.random.default_rng(rows)
    framer = Framer(M.MAVLink_global_position_int_message)
    payload = framer.empty(rows)
    for name in payload.dtype.names or ():
        info = np.iinfo(payload.dtype[name])
        payload[name] = rng.integers(info.min, info.max, rows, endpoint=True)
    payload["hdg"][::2] = 0  # the last field zero: cut
    payload["vz"][::4] = 0
    payload["vy"][::4] = 0
    payload[::7] = np.zeros(1, dtype=payload.dtype)  # every byte zero: one kept
    sysids = rng.integers(1, 256, rows)
    seqs = rng.integers(0, 256, rows)
    got = framer.frame(payload, sysids, seqs)
    assert (rows >= framer_module.FRAME_COMPILED_MIN) == (rows >= 6)
    assert len(got) == rows
    for k in range(rows):
        mav = M.MAVLink(None, srcSystem=int(sysids[k]), srcComponent=1)
        mav.seq = int(seqs[k])
        cls = M.MAVLink_global_position_int_message
        values = [int(payload[name][k]) for name in cls.fieldnames]
        assert got[k] == cls(*values).pack(mav), k


def test_float_messages_match_pymavlink() -> None:
    for cls, values in [
        (M.MAVLink_attitude_message, (10, 0.1, -0.2, 3.0, 0.0, 0.0, -0.25)),
        (M.MAVLink_vfr_hud_message, (25.5, 25.5, 271, 50, 101.5, 0.0)),
        (M.MAVLink_local_position_ned_message, (5, 1.5, -2.5, -10.0, 0.1, 0.2, 0.0)),
    ]:
        framer = Framer(cls)
        payload = framer.empty(1)
        msg = cls(*values)
        for name in cls.fieldnames:
            payload[name] = getattr(msg, name)
        mav = M.MAVLink(None, srcSystem=3, srcComponent=1)
        assert framer.frame(payload, np.array([3]), np.array([0]))[0] == msg.pack(mav)


def _packed(msg: object, sysid: int = 9, v1: bool = False) -> bytes:
    mav = M.MAVLink(None, srcSystem=sysid, srcComponent=1)
    if v1:
        mav.WIRE_PROTOCOL_VERSION = "1.0"
    out: bytes = msg.pack(mav, force_mavlink1=v1)  # type: ignore[attr-defined]
    return out


def test_frames_are_checked_and_zero_extended_like_pymavlink_decodes_them() -> None:
    from mavcodec import FrameReader

    msgs = [
        M.MAVLink_global_position_int_message(5, 1, 2, 3, 0, 0, 0, 0, 0),  # trailing zeros
        M.MAVLink_command_ack_message(43000, 4),
        M.MAVLink_timesync_message(0, 123_000_000),
        M.MAVLink_heartbeat_message(1, 3, 0, 15, 4, 3),
    ]
    reader = FrameReader()
    for msg in msgs:
        for v1 in (False, True):
            raw = _packed(msg, v1=v1)
            (frame,) = reader.frames(raw)
            cls = type(msg)
            assert frame.msg_id == cls.id and frame.sysid == 9 and frame.raw == raw
            assert len(frame.payload) == cls.unpacker.size
            # The full-length payload unpacks to what pymavlink decodes (MAVLink 1
            # carries no extensions: those read as zero).
            fields = cls.unpacker.unpack(frame.payload)
            decoded = reader.decode(frame)
            assert decoded is not None
            for name, value in zip(cls.ordered_fieldnames, fields, strict=True):
                assert getattr(decoded, name) == value
    bad = bytearray(_packed(msgs[0]))
    bad[12] ^= 0xFF  # a payload byte: the CRC no longer matches
    assert reader.frames(bytes(bad)) == []
    assert reader.bad_frames >= 1
    unknown = bytearray(_packed(msgs[3]))
    unknown[7] = 0xEE  # a message id the dialect lacks
    assert reader.frames(bytes(unknown)) == []


def test_the_edge_decodes_frames_as_it_decodes_pymavlink_messages() -> None:
    from bridge.corridor.frames import GeoAnchor
    from bridge.edge import Decoder
    from mavcodec import FrameReader

    dec = Decoder(GeoAnchor(47.0, 8.0, 400.0, 30.0))
    reader = FrameReader()
    for msg in [
        M.MAVLink_global_position_int_message(
            12_300, 470_001_234, 80_004_321, 412_000, 0, -250, 1310, 0, 0
        ),
        M.MAVLink_heartbeat_message(1, 3, 0, 15, 4, 3),
        M.MAVLink_command_ack_message(43002, 0),
        M.MAVLink_timesync_message(0, 5_000_000_000),
        M.MAVLink_timesync_message(1, 5_000_000_000),
        M.MAVLink_statustext_message(4, b"hello", 0, 0),
        M.MAVLink_param_value_message(b"AIRSPEED_MIN", 15.0, 9, 30, 1),
        M.MAVLink_attitude_message(1, 0.1, 0.2, 0.3, 0, 0, 0),
        M.MAVLink_vfr_hud_message(25.0, 25.0, 90, 50, 100.0, 0.0),
    ]:
        (frame,) = reader.frames(_packed(msg))
        assert dec.decode_frame(frame, reader) == dec.decode(reader.decode(frame))
    # Every message a vehicle or a station sends, with the ends of every field's range:
    # what decode_frame gives (struct first, pymavlink only for what it reads) is what
    # decoding every frame with pymavlink would give.
    import random

    from tests import fuzzframes

    chooser = fuzzframes.RandomChooser(random.Random(3))
    classes = fuzzframes.FROM_VEHICLE + fuzzframes.TO_VEHICLE
    for _ in range(2000):
        data = fuzzframes.pack(fuzzframes.message(chooser, classes), 7)
        for frame in reader.frames(data):
            msg = reader.decode(frame)
            assert dec.decode_frame(frame, reader) == (None if msg is None else dec.decode(msg))
    # A run of fixes converted at once (the station's poll): each as decode_frame gives
    # it, a fix off the globe refused in its place.
    fixes = [
        reader.frames(_packed(M.MAVLink_global_position_int_message(*f)))[0]
        for f in [
            (12_300, 470_001_234, 80_004_321, 412_000, 0, -250, 1310, 0, 0),
            (12_400, 950_000_000, 80_004_321, 412_000, 0, -250, 1310, 0, 0),
            (12_500, -469_998_765, -1_799_999_999, -3_000, 0, 2_100, -40, 0, 35_999),
        ]
    ]
    batch = dec.fix_frames([f.payload for f in fixes])
    assert batch == [dec.decode_frame(f, reader) for f in fixes]
    assert batch == [dec.fix_frame(f) for f in fixes]
    assert batch[1] is None and batch[0] is not None and batch[2] is not None


_RANGES = {
    "uint8_t": (0, 255),
    "int8_t": (-128, 127),
    "uint16_t": (0, 65535),
    "int16_t": (-32768, 32767),
    "uint32_t": (0, 2**32 - 1),
    "int32_t": (-(2**31), 2**31 - 1),
    "uint64_t": (0, 2**64 - 1),
    "int64_t": (-(2**63), 2**63 - 1),
}


def _random_fields(cls: type, rng: np.random.Generator, zeros: float) -> list[float | int]:
    """Values for ``cls``'s constructor: random over each field's whole range, some
    zero (trailing zeros are cut on the wire), floats exactly representable in their
    width (float32 for float, as they come back)."""
    out: list[float | int] = []
    for ftype in cls.fieldtypes:  # type: ignore[attr-defined]
        if rng.random() < zeros:
            out.append(0)
        elif ftype == "float":
            out.append(float(np.float32(rng.normal(0.0, 1e4))))
        elif ftype == "double":
            out.append(float(rng.normal(0.0, 1e9)))
        else:
            lo, hi = _RANGES[ftype]
            dtype = np.uint64 if lo == 0 else np.int64
            out.append(int(rng.integers(lo, hi, endpoint=True, dtype=dtype)))
    return out


def test_every_plain_message_packs_and_decodes_as_pymavlink_does() -> None:
    """Every message of the dialect that ``mavcodec.plain`` takes: its frame is byte for
    byte pymavlink's, and the message decoded from it has pymavlink's fields and header;
    with random values, with trailing zeros, and over a MAVLink 1 frame."""
    from mavcodec import FrameReader, plain

    rng = np.random.default_rng(8)
    taken = [cls for mid, cls in M.mavlink_map.items() if plain.is_plain(mid)]
    assert len(taken) > 150
    every_frame = (
        M.MAVLink_command_long_message,
        M.MAVLink_command_ack_message,
        M.MAVLink_timesync_message,
        M.MAVLink_heartbeat_message,
    )
    assert all(plain.is_plain(m.id) for m in every_frame)
    assert not plain.is_plain(M.MAVLINK_MSG_ID_STATUSTEXT)  # a string: pymavlink's
    assert not plain.is_plain(M.MAVLINK_MSG_ID_AUTOPILOT_VERSION)  # arrays: pymavlink's
    reader = FrameReader()
    codec = M.MAVLink(None, srcSystem=42, srcComponent=1)
    for cls in taken:
        for zeros in (0.0, 0.5, 1.0):
            msg = cls(*_random_fields(cls, rng, zeros))
            seq = int(rng.integers(0, 256))
            codec.seq = seq
            ours = plain.pack(msg, seq, 42, 1)
            theirs = msg.pack(codec)
            assert ours == theirs, cls.msgname
            for raw in (ours, msg.pack(codec, force_mavlink1=True)) if cls.id < 256 else (ours,):
                (frame,) = reader.frames(raw)
                fast = plain.decode(frame)
                slow = M.MAVLink(None).decode(bytearray(raw))
                assert fast is not None and type(fast) is type(slow)
                assert fast.to_dict() == slow.to_dict(), cls.msgname
                for attr in ("_msgbuf", "_payload", "_crc", "_signed"):
                    assert getattr(fast, attr) == getattr(slow, attr), (cls.msgname, attr)
                assert vars(fast._header) == vars(slow._header), cls.msgname
                assert fast.get_srcSystem() == 42 and fast.get_seq() == slow.get_seq()
    # What is not plain comes back None: the caller packs and decodes it with pymavlink.
    text = M.MAVLink_statustext_message(4, b"hello", 0, 0)
    assert plain.pack(text, 0, 1, 1) is None
    (frame,) = reader.frames(text.pack(M.MAVLink(None)))
    assert plain.decode(frame) is None
    assert reader.decode(frame).text == "hello"


def _split_both(buf: bytes, whole: bool) -> tuple[Any, Any]:
    """(Python loop, compiled scan) on the same bytes: frames, counts, bytes used."""
    out = []
    for compiled in (False, True):
        reader = FrameReader()
        if compiled:
            frames, used = reader._split_compiled(buf, whole)
        else:
            with pytest.MonkeyPatch.context() as m:
                m.setattr(reader_module, "SCAN_MIN_BYTES", 1 << 30)
                frames, used = reader._split(buf, whole)
        out.append((frames, used, reader.bad_frames, reader.frames_read))
    return out[0], out[1]


@pytest.mark.parametrize("seed", range(4))
def test_the_compiled_scan_finds_what_the_python_loop_finds(seed: int) -> None:
    """``mavcodec.scan`` (long buffers) against ``FrameReader._split``'s own loop, on
    datagrams and stream chunks of valid, corrupt, truncated, MAVLink 1, signed and
    random frames run together: the same frames (every field and byte), the same bad
    frame count and the same bytes consumed."""
    rng = random.Random(seed)
    chooser = RandomChooser(rng)
    key = SigningKey.from_passphrase("scan")
    signer = Signer(key, lambda: 1_800_000_000.0)
    classes = fuzzframes.FROM_VEHICLE + fuzzframes.TO_VEHICLE
    tried = found = 0
    for _ in range(150):
        parts = []
        for _ in range(rng.randint(1, 40)):
            part = fuzzframes.frame(chooser, classes, [1, 2, 250])
            if rng.random() < 0.1 and part[:1] == b"\xfd":
                part = signer.sign(part)
            parts.append(part)
        buf = b"".join(parts)
        for whole in (True, False):
            for cut in (len(buf), rng.randint(0, len(buf))):
                py, compiled = _split_both(buf[:cut], whole)
                assert compiled == py
                tried += 1
                found += len(py[0])
    assert tried == 600 and found > 2000


def test_a_fleets_datagram_is_scanned_compiled() -> None:
    """A datagram of 36 position fixes (one link for a fleet) takes the compiled scan;
    one fix alone the Python loop. Both give pymavlink's messages."""
    mav = M.MAVLink(None, srcSystem=1, srcComponent=1)
    msgs = [
        M.MAVLink_global_position_int_message(
            t, 212_500_000 + t, 816_300_000, 100_000, 0, 1, 2, 0, 9
        )
        for t in range(36)
    ]
    data = b"".join(bytes(m.pack(mav)) for m in msgs)
    assert len(data) >= reader_module.SCAN_MIN_BYTES > len(data) // 36
    reader = FrameReader()
    got = reader.datagram(data)
    assert [m.time_boot_ms for m in got] == list(range(36))
    assert reader.frames_read == 36 and reader.bad_frames == 0


def _flattened(items: list[Any]) -> list[tuple[int, int, int, int, bytes]]:
    """``FrameReader.items``' output as (message, sender, its component, sequence,
    payload) per frame: each ``Rows`` value taken apart into its frames."""
    out = []
    for item in items:
        if isinstance(item, Rows):
            size = len(item.payloads) // len(item.sysids)
            assert size * len(item.sysids) == len(item.payloads)
            assert len(item.compids) == len(item.seqs) == len(item.sysids)
            for k, sid in enumerate(item.sysids):
                payload = item.payloads[k * size : (k + 1) * size]
                out.append((item.msg_id, sid, item.compids[k], item.seqs[k], payload))
        else:
            out.append((item.msg_id, item.sysid, item.compid, item.seq, item.payload))
    return out


@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize("both", [False, True], ids=["fixes", "fixes+acks"])
def test_rows_hold_the_frames_that_frames_gives(seed: int, both: bool) -> None:
    """``FrameReader.items`` (a fleet's datagram of fixes kept as ``Rows``; ``both``: a
    frame's datagram of fixes and ACKs, each kept as ``Rows``) against ``frames``, on
    datagrams of position fixes (and ACKs) mixed with other valid, corrupt, truncated,
    MAVLink 1, signed and random frames: the same frames in the same order (sender and
    zero-extended payload), each run of a kept message one ``Rows`` value, and the
    same frames read and bad frames counted."""
    rng = random.Random(seed)
    chooser = RandomChooser(rng)
    key = SigningKey.from_passphrase("rows")
    signer = Signer(key, lambda: 1_800_000_000.0)
    classes = fuzzframes.FROM_VEHICLE + fuzzframes.TO_VEHICLE
    fix_id = M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT
    ack_id = M.MAVLINK_MSG_ID_COMMAND_ACK
    kept_ids = (fix_id, ack_id) if both else (fix_id,)
    rows_seen = {m: 0 for m in kept_ids}
    for _ in range(150):
        parts = []
        for _ in range(rng.randint(1, 60)):
            draw = rng.random()
            if draw < 0.5:
                fields = [rng.choice([0, rng.randint(-1000, 1000)]) for _ in range(9)]
                fields[0] = abs(fields[0])
                fields[8] = abs(fields[8])
                msg = M.MAVLink_global_position_int_message(*fields)
                part = _packed(msg, rng.randint(1, 254), v1=rng.random() < 0.1)
            elif draw < 0.7:
                command = rng.choice([178, 43000, 511])
                ack = M.MAVLink_command_ack_message(command, rng.randint(0, 5))
                part = _packed(ack, rng.randint(1, 254), v1=rng.random() < 0.1)
            else:
                part = fuzzframes.frame(chooser, classes, [1, 2, 250])
            if rng.random() < 0.05 and part[:1] == b"\xfd":
                part = signer.sign(part)
            parts.append(bytes(part))
        buf = b"".join(parts)
        plain_reader, rows_reader = FrameReader(), FrameReader()
        want = _flattened(plain_reader.frames(buf))
        items = rows_reader.items(buf, 0, kept_ids if both else fix_id)
        assert _flattened(items) == want
        assert (rows_reader.frames_read, rows_reader.bad_frames) == (
            plain_reader.frames_read,
            plain_reader.bad_frames,
        )
        for m in kept_ids:
            count = sum(1 for mid, *_ in want if mid == m)
            kept = [i for i in items if isinstance(i, Rows) and i.msg_id == m]
            if len(buf) >= reader_module.SCAN_MIN_BYTES and count >= reader_module.ROWS_MIN:
                assert kept and all(len(i.sysids) >= 1 for i in kept)
                assert sum(len(i.sysids) for i in kept) == count  # every one in a run
            else:
                assert not kept
            rows_seen[m] += len(kept)
        assert not any(isinstance(i, Rows) and i.msg_id not in kept_ids for i in items)
        for a, b in itertools.pairwise(items):  # runs are whole
            assert not (isinstance(a, Rows) and isinstance(b, Rows) and a.msg_id == b.msg_id)
    assert all(n > 50 for n in rows_seen.values())
