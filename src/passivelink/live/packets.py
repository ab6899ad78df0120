"""Wire format of the packets the two halves exchange, version 1 (little-endian).

    offset size  field
    0      2     magic b"PL"
    2      1     version (1)
    3      1     type: 1 = forward (master -> slave), 2 = backward (slave -> master)
    4      1     flags: bit 0 HOLD (sender's watchdog is tripped); other bits 0
    5      1     reserved, 0
    6      2     payload length L in bytes (multiple of 8, <= 8 * MAX_PAYLOAD_FLOATS)
    8      8     sequence number (u64, at most MAX_SEQ; the sender's step index)
    16     8     send time (f64, sender's monotonic clock [s])
    24     L     payload: L/8 float64 (the controller's forward / backward block, controllers/)
    24+L   32    HMAC-SHA256 over bytes [0, 24+L) with the shared key

Authenticate before parsing. The tag is always the last TAG_LEN bytes of the datagram, so a
receiver checks only the datagram's size against the smallest and largest valid packet, then the
HMAC over everything before the tag -- before any header field is read. Only an authenticated
datagram is parsed (fixed-width unsigned fields, each range-checked); no field of an
unauthenticated datagram is ever used for anything but naming why it was dropped.

A receiver drops with the first reason that applies:
  truncated  shorter than header + tag, or shorter than the declared payload needs
  oversized  longer than the largest valid packet, or declaring a payload above the maximum
  malformed  bad magic, reserved byte or unknown flags set, payload length not a multiple of 8,
             trailing bytes, wrong packet type or payload width for this receiver, non-finite
             numbers
  version    a version other than VERSION
  auth       the HMAC tag does not match
  sequence   (authenticated) a sequence number above MAX_SEQ
  stale      (node level) not newer than the newest accepted sequence number: replays, duplicates,
             reordered packets
For a datagram whose tag does not match, the reason is the first of truncated / oversized /
malformed / version that its bytes show (a diagnosis for the counters, compared with constants
only), else auth: a corrupted or foreign datagram is counted as it was counted before the
authenticate-first order, and nothing it says is acted on.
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
# The receivers keep sequence numbers in float64 (the half's receiver state, the trace's rx_seq):
# integers above 2**53 are not all representable there, so the protocol ends at 2**53 - 1 (285
# thousand years of steps at 1 kHz). A larger one in an authenticated packet is dropped.
MAX_SEQ = 2**53 - 1

DROP_REASONS = ("truncated", "oversized", "malformed", "version", "auth", "sequence", "stale", "ahead", "session",
                "nosession")
# The reasons added by the session layer (live/session.py):
#   ahead      (node level, authenticated) a sequence number more than the window ahead of the
#              sender's step now, by the receiver's clock and its offset estimate
#   session    (authenticated under the long-term key) a handshake message that belongs to no
#              session of this receiver: a replayed or foreign HELLO/ACCEPT/CONFIRM (or a HELLO
#              beyond the slave's answers per period)
#   nosession  a data datagram while no session key is known yet (nothing to authenticate it with)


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
            reason = size_reason(data)
            if reason is not None:
                return reason
            if not self.tag_ok(data):
                return _diagnose(data)
            return self._parse(data, expect_type, width)
        except Exception:  # belt and braces: a bug here must not take a node down
            return "malformed"

    def tag_ok(self, data) -> bool:
        """True if the last TAG_LEN bytes are the tag of the rest under this codec's key (the
        caller has checked the size with size_reason)."""
        end = len(data) - TAG_LEN
        return hmac.compare_digest(self._tag(memoryview(data)[:end]), data[end:])

    def _parse(self, data, expect_type, width):
        size = len(data)
        end = size - TAG_LEN
        # Authenticated: only now are the header's fields read.
        magic, version, ptype, flags, reserved, length, seq, send_t = HEADER.unpack_from(data, 0)
        reason = _header_reason(magic, version, flags, reserved, length)
        if reason is not None:
            return reason
        if end < HEADER_LEN + length:
            return "truncated"
        if end > HEADER_LEN + length:
            return "malformed"
        n = length // 8
        if expect_type is not None and ptype != expect_type:
            return "malformed"
        if ptype not in (TYPE_FORWARD, TYPE_BACKWARD):
            return "malformed"
        if width is not None and n != width:
            return "malformed"
        if seq > MAX_SEQ:
            return "sequence"
        payload = self._floats[n].unpack_from(data, HEADER_LEN)
        if not math.isfinite(send_t) or not all(math.isfinite(x) for x in payload):
            return "malformed"
        return Packet(ptype, flags, seq, send_t, payload)


def size_reason(data) -> str | None:
    """"truncated" / "oversized" from the datagram's size alone, or None. The size is a property of
    the datagram, not a header field: it bounds the work (no HMAC over a 64 kB flood datagram) and
    locates the tag."""
    size = len(data)
    if size < MIN_DATAGRAM:
        return "truncated"
    if size > MAX_DATAGRAM:
        return "oversized"
    return None


def decode_any(codecs, data, expect_type: int | None = None, width: int | None = None):
    """(index of the codec whose key authenticates `data`, Packet or reason), or (-1, reason) if
    none does. For a receiver that knows several session keys (the proxy): one HMAC per key tried,
    at most len(codecs). Never raises."""
    try:
        reason = size_reason(data)
        if reason is not None:
            return -1, reason
        for i, c in enumerate(codecs):
            if c.tag_ok(data):
                return i, c._parse(data, expect_type, width)
        return -1, (_diagnose(data) if codecs else "nosession")
    except Exception:
        return -1, "malformed"


# The checks the diagnosis makes on the fixed-width header (each byte/short compared with constants).
_LAYOUT = struct.Struct("<2sBxBBH")


def _header_reason(magic, version, flags, reserved, length):
    """Why a header's fixed-width fields are not a valid header (a drop reason), or None. The same
    checks serve an authenticated datagram (decode) and the diagnosis of one that failed."""
    if magic != MAGIC:
        return "malformed"
    if version != VERSION:
        return "version"
    if length > 8 * MAX_PAYLOAD_FLOATS:
        return "oversized"
    if length % 8 or reserved or flags & ~KNOWN_FLAGS:
        return "malformed"
    return None


def _diagnose(data) -> str:
    """Why a datagram of valid size failed authentication, for the counters only (module docstring).

    Reads the magic, version, flags, reserved byte and declared length as fixed-width unsigned
    values and compares them with constants; the result never selects anything but a counter."""
    magic, version, flags, reserved, length = _LAYOUT.unpack_from(data, 0)
    reason = _header_reason(magic, version, flags, reserved, length)
    if reason is not None:
        return reason
    need = HEADER_LEN + length + TAG_LEN
    if len(data) < need:
        return "truncated"
    if len(data) > need:
        return "malformed"
    return "auth"


def new_counters() -> dict:
    """Drop counters by reason, plus 'accepted' and 'superseded' (valid, newer, but overtaken
    within the same drain by an even newer packet -- normal under random delay, not an error)."""
    d = {r: 0 for r in DROP_REASONS}
    d["accepted"] = 0
    d["superseded"] = 0
    return d
