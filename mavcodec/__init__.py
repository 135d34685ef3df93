"""MAVLink 2 on bytes, shared by ``sim`` and ``bridge`` (a leaf over pymavlink's codec).

- ``FrameReader``: splits what a transport delivered into checked ``Frame`` values
  (length and CRC checked, payload at full length, for a caller's own ``struct``
  unpacking of hot messages) and decodes any frame with pymavlink's generated codec.
  A datagram is parsed on its own (a stray byte in one datagram, or from one sender,
  never swallows the next); a stream (TCP) keeps a buffer per connection. Bad
  frames are counted, never raised. ``FrameReader.items`` keeps a datagram's runs of
  one message (a fleet's position fixes) as ``Rows``: system ids and payloads.
- ``Framer``: vectorised framing of one fixed-layout message for many systems at once,
  byte for byte what pymavlink's ``pack`` gives; ``payload_dtype`` is its row layout,
  for reading many payloads of one message at once.
- ``plain``: whole messages without arrays or strings (commands, ACKs, TIMESYNC,
  heartbeats) packed and decoded with one ``struct`` call, the bytes and message
  objects pymavlink gives; ``FrameReader.decode`` and both ends' ``pack`` use it.
"""

from mavcodec.framer import Framer, crc_x25, payload_dtype
from mavcodec.reader import Frame, FrameReader, Rows

__all__ = ["Frame", "FrameReader", "Framer", "Rows", "crc_x25", "payload_dtype"]
