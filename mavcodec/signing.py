"""MAVLink 2 message signing on frame bytes (the MAVLink signing protocol).

A signed frame has incompat flag 0x01 and 13 bytes after its CRC: the link id, a 48-bit
timestamp (10 us units since 2015-01-01 GMT) and the first 6 bytes of
SHA-256(secret key + the frame from its magic byte to the timestamp). A receiver takes
a frame only when its signature checks and its timestamp is newer than the last one of
its stream (system, component, link id); a stream it has not seen must be no more than
a minute behind the receiver's own timestamp. So a replayed frame is refused.

``SigningKey.from_file`` reads a key file: one line, either a passphrase (the key is
SHA-256 of it, as MAVProxy's ``signing key PASSPHRASE`` makes it) or 64 hex digits (the
key itself). A key file that others may read is refused.

``Signer.sign`` signs every MAVLink 2 frame of a datagram (frames built unsigned by
pymavlink or by ``Framer``); ``Verifier.check`` checks one ``Frame``.
"""

from __future__ import annotations

import hashlib
import hmac
import stat
import struct
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from mavcodec.framer import crc_x25
from mavcodec.reader import _LAYOUT, SIGNATURE_LEN, SIGNED, V2, V2_HEADER, V2_OVERHEAD, Frame

EPOCH_2015_UNIX_S = 1_420_070_400
NEW_STREAM_WINDOW = 6_000_000
"""A first frame of a stream may be this far (1 minute in 10 us units) behind us."""


class SigningError(ValueError):
    """A key file that cannot be used; the message names it."""


def signing_timestamp(unix_s: float) -> int:
    """Seconds since 1970 -> signing time (10 us units since 2015-01-01)."""
    return max(0, int((unix_s - EPOCH_2015_UNIX_S) * 1e5))


@dataclass(frozen=True)
class SigningKey:
    secret: bytes = field(repr=False)
    """Never printed."""
    source: str = field(default="<key>", compare=False)

    def __post_init__(self) -> None:
        if len(self.secret) != 32:
            raise SigningError(f"{self.source}: a signing key is 32 bytes")

    @classmethod
    def from_passphrase(cls, passphrase: str, source: str = "<passphrase>") -> SigningKey:
        return cls(hashlib.sha256(passphrase.encode("ascii")).digest(), source)

    @classmethod
    def from_file(cls, path: str | Path) -> SigningKey:
        p = Path(path)
        try:
            st = p.stat()
        except OSError as exc:
            raise SigningError(f"{p}: cannot read the signing key: {exc.strerror}") from None
        if not stat.S_ISREG(st.st_mode):
            raise SigningError(f"{p}: the signing key must be a regular file")
        if st.st_mode & 0o077:
            raise SigningError(
                f"{p}: the signing key may be read by others (mode {stat.S_IMODE(st.st_mode):o});"
                f" chmod 600 {p}"
            )
        if st.st_size > 4096:
            raise SigningError(f"{p}: a signing key file is one short line")
        try:
            text = p.read_text(encoding="ascii").strip()
        except (OSError, UnicodeDecodeError):
            raise SigningError(f"{p}: the signing key must be ASCII text") from None
        if not text or any(c.isspace() for c in text):
            raise SigningError(
                f"{p}: expected one passphrase without spaces, or 64 hex digits (the key)"
            )
        if len(text) == 64 and all(c in "0123456789abcdefABCDEF" for c in text):
            return cls(bytes.fromhex(text), str(p))
        return cls.from_passphrase(text, str(p))


@dataclass
class Signer:
    """Signs outgoing frames on one link; timestamps from ``unix_s`` (the caller's
    clock), strictly increasing."""

    key: SigningKey
    unix_s: Callable[[], float]
    link_id: int = 0
    _last: int = 0
    signed: int = 0

    def _timestamp(self) -> int:
        self._last = max(self._last + 1, signing_timestamp(self.unix_s()))
        return self._last

    def sign(self, data: bytes) -> bytes:
        """``data`` with every unsigned MAVLink 2 frame in it signed (other bytes, and
        MAVLink 1 frames, which cannot be signed, are dropped)."""
        out = bytearray()
        i, n = 0, len(data)
        while i + V2_OVERHEAD <= n:
            if data[i] != V2:
                i += 1
                continue
            size = data[i + 1] + V2_OVERHEAD
            signed_already = data[i + 2] & SIGNED
            if signed_already:
                size += SIGNATURE_LEN
            if i + size > n:
                break
            frame = data[i : i + size]
            out += frame if signed_already else self._sign_frame(frame)
            i += size
        return bytes(out)

    def _sign_frame(self, frame: bytes) -> bytes:
        msg_id = frame[7] | frame[8] << 8 | frame[9] << 16
        layout = _LAYOUT.get(msg_id)
        crc_extra = layout[0] if layout is not None else b"\x00"
        head = bytearray(frame[: V2_HEADER + frame[1]])
        head[2] |= SIGNED
        crc = crc_x25(bytes(head[1:]) + crc_extra)
        body = bytes(head) + struct.pack("<H", crc)
        tail = bytes([self.link_id]) + self._timestamp().to_bytes(6, "little")
        sig = hashlib.sha256(self.key.secret + body + tail).digest()[:6]
        self.signed += 1
        return body + tail + sig


@dataclass
class Verifier:
    """Checks incoming frames against one key: a valid signature, and a timestamp newer
    than its stream's last (no replays)."""

    key: SigningKey
    unix_s: Callable[[], float]
    _streams: dict[tuple[int, int, int], int] = field(default_factory=dict)
    _local: int = 0
    unsigned: int = 0
    bad_signatures: int = 0
    replays: int = 0

    def check(self, frame: Frame) -> bool:
        raw = frame.raw
        if not frame.signed or raw[0] != V2 or len(raw) < V2_OVERHEAD + SIGNATURE_LEN:
            self.unsigned += 1
            return False
        body, tail, sig = raw[:-SIGNATURE_LEN], raw[-SIGNATURE_LEN:-6], raw[-6:]
        want = hashlib.sha256(self.key.secret + body + tail).digest()[:6]
        if not hmac.compare_digest(want, sig):
            self.bad_signatures += 1
            return False
        link_id = tail[0]
        stamp = int.from_bytes(tail[1:7], "little")
        stream = (frame.sysid, frame.compid, link_id)
        self._local = max(self._local, signing_timestamp(self.unix_s()))
        last = self._streams.get(stream)
        if (last is not None and stamp <= last) or (
            last is None and stamp + NEW_STREAM_WINDOW < self._local
        ):
            self.replays += 1
            return False
        self._streams[stream] = stamp
        self._local = max(self._local, stamp)
        return True

    @property
    def refused(self) -> int:
        return self.unsigned + self.bad_signatures + self.replays


__all__ = ["Signer", "SigningError", "SigningKey", "Verifier", "signing_timestamp"]
