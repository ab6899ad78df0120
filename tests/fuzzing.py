"""Random and adversarial datagrams for the live receivers, each with the reason it must be dropped.

`corpus(key, n, ptype, width, seed)` returns n datagrams aimed at a receiver of packet type
`ptype` and payload width `width`, and, for each, what the receiver must do with it, worked out
from how the datagram was made (never by calling the decoder):

  - a drop reason of packets.DROP_REASONS (the node and the proxy agree on these), or
  - FRESH: a genuine packet with the next sequence number (the node accepts or supersedes it),
  - REPLAY: a genuine packet sent before (the node counts it stale, the proxy relays it),
  - OTHER_WIDTH: authenticated, right type, another payload width (the node drops it as
    malformed; the proxy, which does not know the controller, relays it),
  - FAR_SEQ: authenticated, sequence number far ahead but within MAX_SEQ (proxy corpus only: a
    node would accept it and then count everything after it stale).

Kinds and shares: random bytes of every size from 0 to the 65507-byte UDP maximum, random bytes
behind a valid-looking header (huge sequence numbers up to 2**64 - 1, random tag), truncations and
extensions of valid packets, single-bit flips of valid packets (header and body), and, with the
key, valid tags on absurd contents: sequence numbers from 2**53 to 2**64 - 1, non-finite send times
and payloads, other packet types, versions, flags, reserved bytes, declared lengths, magic.
"""

from __future__ import annotations

import hashlib
import hmac
import math
import random
import struct

from passivelink.live import packets as pk

FRESH, REPLAY, OTHER_WIDTH, FAR_SEQ = "fresh", "replay", "other_width", "far_seq"
UDP_MAX = 65507  # the largest UDP payload over IPv4

# (kind, share of the corpus). The shares add up to 1.
KINDS = (
    ("empty", 0.01), ("short", 0.07), ("random", 0.12), ("random_header", 0.10), ("oversized", 0.02),
    ("cut", 0.10), ("extended", 0.07), ("bit_flip", 0.13), ("length_flip", 0.02),
    ("auth_seq", 0.06), ("auth_time", 0.02), ("auth_payload", 0.02), ("auth_type", 0.02), ("auth_width", 0.02),
    ("auth_flags", 0.01), ("auth_version", 0.01), ("auth_length", 0.01), ("auth_magic", 0.01),
    ("fresh", 0.12), ("replay", 0.04),
)


def _length_reason(length: int, end: int) -> str:
    """The reason for a header with a valid magic/version declaring `length`, its tag at `end`."""
    if length > 8 * pk.MAX_PAYLOAD_FLOATS:
        return "oversized"
    if length % 8:
        return "malformed"
    return "truncated" if end < pk.HEADER_LEN + length else "malformed"


def _flip_reason(byte: int, bit: int, length: int, end: int) -> str:
    """The reason for a valid packet with bit `bit` of byte `byte` flipped (the tag no longer fits)."""
    if byte < 2:
        return "malformed"  # magic
    if byte == 2:
        return "version"
    if byte == 4:
        return "auth" if bit == 0 else "malformed"  # the HOLD flag is a known flag
    if byte == 5:
        return "malformed"  # reserved
    if byte in (6, 7):
        flipped = length ^ (1 << (bit + 8 * (byte - 6)))
        return _length_reason(flipped, end) if flipped != length else "auth"
    return "auth"  # type, sequence number, send time, payload, tag


def corpus(key: bytes, n: int, ptype: int, width: int, seed: int = 0, far_seq: bool = False):
    """n datagrams and the expected outcome of each (module docstring), in a seeded random order
    of kinds; genuine packets carry increasing sequence numbers 0, 1, 2, ..."""
    rng = random.Random(seed)  # scalar draws: far cheaper than numpy's per call
    key_mac = hmac.new(key, digestmod=hashlib.sha256)  # the test holds the key: it signs what it likes

    def sign(body: bytes) -> bytes:
        m = key_mac.copy()
        m.update(body)
        return body + m.digest()

    def body(seq, send_t=1.0, payload=None, p=ptype, flags=0, version=pk.VERSION, reserved=0, length=None,
             magic=pk.MAGIC):
        payload = (0.0,) * width if payload is None else payload
        length = 8 * len(payload) if length is None else length
        return (pk.HEADER.pack(magic, version, p, flags, reserved, length, seq, send_t)
                + struct.pack(f"<{len(payload)}d", *payload))

    kinds = rng.choices([k for k, _ in KINDS], weights=[w for _, w in KINDS], k=n)
    noise = rng.randbytes(2 * UDP_MAX)  # oversized datagrams are slices of it (64 MB of fresh random bytes per 100k is slow)
    sent_good: list[bytes] = []
    next_seq = 0
    good_len = pk.HEADER_LEN + 8 * width + pk.TAG_LEN
    out = []
    for kind in kinds:
        if kind in ("replay", "cut", "extended", "bit_flip", "length_flip") and not sent_good:
            kind = "fresh"  # these need a genuine packet to start from
        if kind == "empty":
            d, why = b"", "truncated"
        elif kind == "short":
            d, why = rng.randbytes(rng.randrange(1, pk.MIN_DATAGRAM)), "truncated"
        elif kind == "random":
            d = bytearray(rng.randbytes(rng.randrange(pk.MIN_DATAGRAM, pk.MAX_DATAGRAM + 1)))
            if d[:2] == pk.MAGIC:
                d[0] ^= 0xFF
            d, why = bytes(d), "malformed"
        elif kind == "random_header":
            npay = rng.randrange(0, pk.MAX_PAYLOAD_FLOATS + 1)
            seq = rng.choice([rng.randrange(0, 2**62), 2**63 + rng.randrange(0, 2**62), 2**64 - 1])
            d = (pk.HEADER.pack(pk.MAGIC, pk.VERSION, ptype, 0, 0, 8 * npay, seq, rng.gauss(0.0, 1.0))
                 + rng.randbytes(8 * npay + pk.TAG_LEN))
            why = "auth"
        elif kind == "oversized":
            size = UDP_MAX if rng.random() < 0.1 else rng.randrange(pk.MAX_DATAGRAM + 1, UDP_MAX + 1)
            at = rng.randrange(0, len(noise) - size + 1)
            d, why = noise[at:at + size], "oversized"
        elif kind == "cut":
            g = sent_good[rng.randrange(len(sent_good))]
            d, why = g[:rng.randrange(0, len(g))], "truncated"
        elif kind == "extended":
            g = sent_good[rng.randrange(len(sent_good))]
            d = g + rng.randbytes(rng.randrange(1, 400))
            why = "oversized" if len(d) > pk.MAX_DATAGRAM else "malformed"
        elif kind in ("bit_flip", "length_flip"):
            g = bytearray(sent_good[rng.randrange(len(sent_good))])
            byte = rng.randrange(6, 8) if kind == "length_flip" else rng.randrange(0, len(g))
            if kind == "bit_flip" and byte in (6, 7):
                byte = 8
            bit = rng.randrange(0, 8)
            g[byte] ^= 1 << bit
            d, why = bytes(g), _flip_reason(byte, bit, 8 * width, len(g) - pk.TAG_LEN)
        elif kind == "auth_seq":
            seq = rng.choice([pk.MAX_SEQ + 1, 2**63, 2**64 - 1, rng.randrange(pk.MAX_SEQ + 1, 2**64)])
            d, why = sign(body(seq)), "sequence"
        elif kind == "auth_time":
            d, why = sign(body(next_seq, send_t=rng.choice([math.nan, math.inf, -math.inf]))), "malformed"
        elif kind == "auth_payload":
            pay = [0.0] * width
            pay[rng.randrange(width)] = rng.choice([math.nan, math.inf, -math.inf])
            d, why = sign(body(next_seq, payload=tuple(pay))), "malformed"
        elif kind == "auth_type":
            other = rng.choice([t for t in (0, pk.TYPE_FORWARD, pk.TYPE_BACKWARD, 3, 255) if t != ptype])
            d, why = sign(body(next_seq, p=other)), "malformed"
        elif kind == "auth_width":
            w = rng.choice([x for x in range(pk.MAX_PAYLOAD_FLOATS + 1) if x != width])
            d, why = sign(body(next_seq, payload=(0.0,) * w)), OTHER_WIDTH
        elif kind == "auth_flags":
            if rng.random() < 0.5:
                d = sign(body(next_seq, flags=rng.randrange(2, 256)))
            else:
                d = sign(body(next_seq, reserved=rng.randrange(1, 256)))
            why = "malformed"
        elif kind == "auth_version":
            d, why = sign(body(next_seq, version=rng.choice([v for v in range(256) if v != pk.VERSION]))), "version"
        elif kind == "auth_length":
            length = rng.choice([x for x in range(0, 8 * pk.MAX_PAYLOAD_FLOATS + 1, 8) if x != 8 * width])
            d = sign(body(next_seq, length=length))
            why = _length_reason(length, good_len - pk.TAG_LEN)
        elif kind == "auth_magic":
            d, why = sign(body(next_seq, magic=b"LP")), "malformed"
        elif kind == "replay":
            d, why = sent_good[rng.randrange(len(sent_good))], REPLAY
        else:  # fresh
            if far_seq and rng.random() < 0.05:
                d, why = sign(body(rng.randrange(2**40, pk.MAX_SEQ + 1))), FAR_SEQ
            else:
                d, why = sign(body(next_seq, send_t=float(next_seq) * 1e-3)), FRESH
                next_seq += 1
                sent_good.append(d)
        out.append((d, why))
    return out


def node_expectation(items) -> tuple[dict, int]:
    """Counter values a node must reach for these datagrams: {reason: count}, and how many genuine
    fresh packets it must take (accepted + superseded: the split depends on the drains)."""
    want = {r: 0 for r in pk.DROP_REASONS}
    fresh = 0
    for _, why in items:
        if why == FRESH:
            fresh += 1
        elif why == REPLAY:
            want["stale"] += 1
        elif why == OTHER_WIDTH:
            want["malformed"] += 1
        else:
            want[why] += 1
    return want, fresh


def proxy_expectation(items) -> tuple[dict, int]:
    """(rejected {reason: count}, packets it must log and schedule) for a proxy leg."""
    from passivelink.live.proxy import REJECT_REASONS

    want = {r: 0 for r in REJECT_REASONS}
    taken = 0
    for _, why in items:
        if why in (FRESH, REPLAY, OTHER_WIDTH, FAR_SEQ):
            taken += 1
        else:
            want[why] += 1
    return want, taken


def batches(items, max_count: int, max_bytes: int):
    """Consecutive slices of at most max_count datagrams and max_bytes (the receiver's socket
    buffer must hold a whole slice: the kernel drops what does not fit, uncounted by the node)."""
    i = 0
    while i < len(items):
        j, size = i, 0
        while j < len(items) and j - i < max_count and (j == i or size + len(items[j][0]) <= max_bytes):
            size += len(items[j][0]) + 1024  # per-datagram overhead in the kernel's accounting
            j += 1
        yield items[i:j]
        i = j


def udp_socket_state(port: int) -> tuple[int, int] | None:
    """(bytes queued, datagrams dropped) by the kernel for the local IPv4 UDP socket bound to
    `port` (/proc/net/udp), or None if not found. Dropped: never seen by the receiver because its
    buffer was full."""
    try:
        lines = open("/proc/net/udp").read().splitlines()[1:]
    except OSError:
        return None
    for line in lines:
        f = line.split()
        if int(f[1].rsplit(":", 1)[1], 16) == port:
            return int(f[4].split(":")[1], 16), int(f[-1])
    return None

