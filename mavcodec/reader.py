"""Splitting datagrams and streams into MAVLink frames, decoded by pymavlink."""

from __future__ import annotations

from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

V1 = 0xFE
V2 = 0xFD
SIGNED = 0x01
V1_OVERHEAD = 8
V2_OVERHEAD = 12
SIGNATURE_LEN = 13


class FrameReader:
    """Decodes MAVLink 1 and 2 frames; one reader per peer link."""

    def __init__(self) -> None:
        self._codec = mavlink.MAVLink(None)
        self._codec.robust_parsing = True
        self._streams: dict[int, bytearray] = {}
        self.bad_frames = 0
        self.frames = 0

    def datagram(self, data: bytes, stream: int = 0) -> list[Any]:
        """Decoded messages in ``data`` (stream 0: a whole datagram, parsed alone)."""
        if stream == 0:
            out, _ = self._split(memoryview(data), whole=True)
            return out
        buf = self._streams.setdefault(stream, bytearray())
        buf += data
        out, used = self._split(memoryview(buf), whole=False)
        del buf[:used]
        if len(buf) > 1 << 20:  # a stream that never frames: drop what cannot be a frame
            buf.clear()
        return out

    def _split(self, view: memoryview, whole: bool) -> tuple[list[Any], int]:
        """(messages, bytes consumed). In a stream a partial frame at the end is left for
        the next bytes; in a whole datagram it is skipped byte by byte (a corrupt length
        must not hide the frames after it)."""
        out: list[Any] = []
        i, n = 0, len(view)
        decode = self._codec.decode
        while i < n:
            magic = view[i]
            if magic == V2:
                if n - i < 3 and not whole:
                    break
                if n - i < 3:
                    self.bad_frames += 1
                    break
                size = view[i + 1] + V2_OVERHEAD + (SIGNATURE_LEN if view[i + 2] & SIGNED else 0)
            elif magic == V1:
                if n - i < 2:
                    if whole:
                        self.bad_frames += 1
                    break
                size = view[i + 1] + V1_OVERHEAD
            else:
                i += 1  # not a frame start: skip to the next marker
                while i < n and view[i] not in (V1, V2):
                    i += 1
                self.bad_frames += 1
                continue
            if n - i < size:
                if not whole:
                    break
                self.bad_frames += 1
                i += 1
                while i < n and view[i] not in (V1, V2):
                    i += 1
                continue
            try:
                msg = decode(bytearray(view[i : i + size]))
            except Exception:
                self.bad_frames += 1
                i += 1
                continue
            i += size
            self.frames += 1
            out.append(msg)
        return out, i
