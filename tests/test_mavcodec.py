"""The vectorized framer gives exactly pymavlink's bytes."""

from __future__ import annotations

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as M

from mavcodec import Framer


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
