"""Wire format of the packets the two halves exchange, version 1 (little-endian).

    offset size  field
    0      2     magic b"PL"
    2      1     version (1)
    3      1     type: 1 = forward (master -> slave), 2 = backward (slave -> master)
    4      1     flags: bit 0 HOLD (sender's watchdog is tripped); other bits 0
    5      1     reserved, 0
    6      2     payload length L in bytes (multiple of 8, <= 8 * MAX_PAYLOAD_FLOATS)
    8      8     sequence number (u64; the sender's step index)
    16     8     send time (f64, sender's monotonic clock [s])
    24     L     payload: L/8 float64 (the controller's forward / backward block, controllers/)
    24+L   32    HMAC-SHA256 over bytes [0, 24+L) with the shared key

A receiver checks, in this order, and drops with the first reason that applies:
  truncated  shorter than header + tag, or shorter than the declared payload needs
  oversized  longer than the largest valid packet, or declaring a payload above the maximum
  malformed  bad magic, reserved byte or unknown flags set, payload length not a multiple of 8,
             trailing bytes, wrong packet type or payload width for this receiver, non-finite
             numbers (checked after authentication)
  version    a version other than VERSION (the rest of the layout may then differ)
  auth       the HMAC tag does not match
  stale      (node level) not newer than the newest accepted sequence number: replays, duplicates,
             reordered packets
`decode` never raises: any bytes give either a Packet or a reason string (tests fuzz it).
"""

from __future__ import annotations

import hashlib
import hmac
import math
import struct
from typing import NamedTuple

MAGIC = b"PL"
VERSION = 1
TYPE_FORWARD = 1
TYPE_BACKWARD = 2
FLAG_HOLD = 0x01
KNOWN_FLAGS = FLAG_HOLD
MAX_PAYLOAD_FLOATS = 32

HEADER = struct.Struct("<2sBBBBHQd")
HEADER_LEN = HEADER.size  # 24
TAG_LEN = 32
MIN_DATAGRAM = HEADER_LEN + TAG_LEN
MAX_DATAGRAM = HEADER_LEN + 8 * MAX_PAYLOAD_FLOATS + TAG_LEN
MAX_SEQ = 2**64 - 1

DROP_REASONS = ("truncated", "oversized", "malformed", "version", "auth", "stale")


class Packet(NamedTuple):
    ptype: int
    flags: int
    seq: int
    send_t: float
    payload: tuple  # floats


class Codec:
    """Encoder/decoder bound to one shared key (the HMAC state is keyed once, copied per packet)."""

    def __init__(self, key: bytes):
        if not isinstance(key, (bytes, bytearray)) or len(key) < 16:
            raise ValueError("the shared key must be at least 16 bytes")
        self._mac = hmac.new(bytes(key), digestmod=hashlib.sha256)
        self._floats = {n: struct.Struct(f"<{n}d") for n in range(MAX_PAYLOAD_FLOATS + 1)}

    def _tag(self, body) -> bytes:
        m = self._mac.copy()
        m.update(body)
        return m.digest()

    def encode(self, ptype: int, seq: int, send_t: float, payload, flags: int = 0) -> bytes:
        """Bytes of one packet. `payload`: a sequence of floats (at most MAX_PAYLOAD_FLOATS)."""
        n = len(payload)
        if n > MAX_PAYLOAD_FLOATS:
            raise ValueError(f"payload of {n} floats exceeds {MAX_PAYLOAD_FLOATS}")
        body = HEADER.pack(MAGIC, VERSION, ptype, flags, 0, 8 * n, seq, send_t) + self._floats[n].pack(*payload)
        return body + self._tag(body)

    def decode(self, data: bytes, expect_type: int | None = None, width: int | None = None):
        """A Packet, or the drop reason (one of DROP_REASONS) as a string. Never raises."""
        try:
            return self._decode(data, expect_type, width)
        except Exception:  # belt and braces: a bug here must not take a node down
            return "malformed"

    def _decode(self, data, expect_type, width):
        size = len(data)
        if size < MIN_DATAGRAM:
            return "truncated"
        if size > MAX_DATAGRAM:
            return "oversized"
        magic, version, ptype, flags, reserved, length, seq, send_t = HEADER.unpack_from(data, 0)
        if magic != MAGIC:
            return "malformed"
        if version != VERSION:
            return "version"
        if length > 8 * MAX_PAYLOAD_FLOATS:
            return "oversized"
        if length % 8 or reserved or flags & ~KNOWN_FLAGS:
            return "malformed"
        end = HEADER_LEN + length
        if size < end + TAG_LEN:
            return "truncated"
        if size > end + TAG_LEN:
            return "malformed"
        tag = data[end:end + TAG_LEN]
        if not hmac.compare_digest(self._tag(memoryview(data)[:end]), tag):
            return "auth"
        n = length // 8
        if expect_type is not None and ptype != expect_type:
            return "malformed"
        if width is not None and n != width:
            return "malformed"
        payload = self._floats[n].unpack_from(data, HEADER_LEN)
        if not math.isfinite(send_t) or not all(math.isfinite(x) for x in payload):
            return "malformed"
        return Packet(ptype, flags, seq, send_t, payload)


def peek_seq(data: bytes) -> int | None:
    """Sequence number from the header without authenticating (the proxy holds no key)."""
    if len(data) < HEADER_LEN or data[:2] != MAGIC or data[2] != VERSION:
        return None
    return HEADER.unpack_from(data, 0)[6]


def new_counters() -> dict:
    """Drop counters by reason, plus 'accepted' and 'superseded' (valid, newer, but overtaken
    within the same drain by an even newer packet -- normal under random delay, not an error)."""
    d = {r: 0 for r in DROP_REASONS}
    d["accepted"] = 0
    d["superseded"] = 0
    return d
