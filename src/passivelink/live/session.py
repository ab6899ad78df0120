"""Sessions: a handshake under the long-term key derives per-session, per-direction packet keys;
the same exchange gives NTP-style clock-offset samples and the peer's step clock.

Why. With the long-term key on every packet, a datagram captured in an earlier run (same key
file) authenticates in any later one, and a stream reflected back at its sender authenticates
too. Here the data packets of a session are tagged with keys that only this session has:

    PRK       = HKDF-Extract(salt = nonce_m || nonce_s, IKM = long-term key)       (RFC 5869, 2.2)
    K_forward = HKDF-Expand(PRK, "passivelink/1 forward"  || sid, 32)              (RFC 5869, 2.3)
    K_backward= HKDF-Expand(PRK, "passivelink/1 backward" || sid, 32)

nonce_m is fresh for every master run, nonce_s for every slave answer, sid (u64) names the session.
A packet of an earlier session fails the tag under this session's keys (`auth`); a forward packet
reflected to the master is checked with K_backward and fails the same way. Nothing about the data
packet format changes (packets.py): only the key that tags it.

Handshake (messages of HS_SIZE bytes, tagged with the long-term key; no data packet has this size,
so a receiver picks the key by the datagram's size, never by a header field):

    HELLO   master -> slave   sid, nonce_m,            t1 (master send),          t0_m
    ACCEPT  slave  -> master  sid, nonce_m, nonce_s,   t1 echo, t2 (recv), t3 (send), t0_s
    CONFIRM master -> slave   sid, nonce_m, nonce_s,   t3 echo, t4 (recv), t5 (send), t0_m

The master derives the keys on the first ACCEPT that echoes its own sid and nonce_m; the slave
keeps every answered HELLO as a *pending* session (a few, newest kept) and switches to one only on
a CONFIRM echoing the nonce_s it chose -- which only a holder of the long-term key who saw that
answer can produce. A replayed HELLO therefore makes the slave answer, and nothing else: its
current session and its receiver are untouched. A replayed ACCEPT or CONFIRM echoes nonces of
another session and is dropped (`session`). The master repeats HELLO every HELLO_RETRY_S until a
data packet of the session arrives from the slave, then every PROBE_S (clock samples during the
run; the slave answers probes of its current session with the same nonce_s).

Axes. Every handshake message carries its sender's configuration word (the u32 after the type,
`config_word`): the devices' number of axes (simulation.dof) and the passivity mode's variant of the
controller (per-axis or vector). The payload of a data packet is the controller's blocks for that
configuration; two vector-mode payloads of 2 and 3 axes have the same width, so the receiver's width
check alone cannot tell them apart. A node whose peer's word differs derives no keys and records the
mismatch (`config_mismatch`, one line naming both configurations; counted as `config`); the slave
answers such a HELLO with an ACCEPT of its own word and no nonce, so the master learns it too. Both
nodes then stop (`passivelink node` exits 2). A 1-DOF per-axis node's word is 0, the value the field
had before.

Clock offset (NTP, RFC 5905 8): of a round trip with send t_a, peer receive t_b, peer send t_c and
receive t_d (each on its sender's clock),

    theta = ((t_b - t_a) + (t_c - t_d)) / 2   (peer clock - own clock)
    delta = (t_d - t_a) - (t_c - t_b)         (round-trip time on the wire)

and, since neither one-way delay is negative, the true offset lies in theta +- delta / 2. Each node
keeps the sample of smallest delta among its last CLOCK_SAMPLES: offset and uncertainty (the half
width of that interval), logged on every row. The master gets a sample from each ACCEPT, the slave
from each CONFIRM.

Sequence window. Both sides tell their step-0 instant t0 (on their own clock) in the handshake, so
a receiver knows the sender's current step: (now + theta - t0_peer) / dt. A data packet whose
sequence number is more than the window (`window_s`, plus the offset's uncertainty) ahead of that
was not sent yet by an honest sender: it is dropped (`ahead`) without touching the receiver, so no
single authentic-looking high sequence number can make the genuine stream stale for longer than
the window. A re-handshake (a new session) re-synchronises: new t0, new offset.
"""

from __future__ import annotations

import hashlib
import hmac
import math
import secrets
import struct
from dataclasses import dataclass

from . import packets as pk

HELLO, ACCEPT, CONFIRM = 3, 4, 5
HS_BODY = struct.Struct("<2sBBIQ16s16sdddd4x")  # magic, version, type, config u32, sid, nonces, 4 times
HS_SIZE = HS_BODY.size + pk.TAG_LEN  # 116: 4 mod 8, while every data packet is 0 mod 8
NONCE_LEN = 16
HELLO_RETRY_S = 0.02  # master: HELLO period until the slave's data arrives
PROBE_S = 1.0  # master: HELLO period during the run (clock samples)
CLOCK_SAMPLES = 8  # best-of-the-last-N samples for the offset estimate
PENDING_MAX = 8  # slave: answered HELLOs kept waiting for their CONFIRM
WINDOW_S = 0.1  # default sequence window [s] ahead of the sender's step now
REPLIES_PER_DRAIN = 8  # slave: at most this many ACCEPTs per period (a HELLO flood costs little)
NO_NONCE = bytes(NONCE_LEN)
_INFO = b"passivelink/1 "
AXES_MODES = ("per-axis", "vector")


def config_word(ndof: int, axes: str) -> int:
    """The configuration word of the handshake: (ndof - 1) | mode << 8 (mode 0 per-axis, 1 vector),
    so a 1-DOF per-axis node's word is 0."""
    return (int(ndof) - 1) | (AXES_MODES.index(axes) << 8)


def describe_config(word: int) -> str:
    """'simulation.dof = 3, passivity mode vector' for a configuration word (or what is unknown)."""
    nd, mode = (word & 0xFF) + 1, word >> 8
    return f"simulation.dof = {nd}, passivity mode {AXES_MODES[mode] if mode < len(AXES_MODES) else f'#{mode}'}"


def hkdf_extract(salt: bytes, ikm: bytes) -> bytes:
    """RFC 5869 2.2: PRK = HMAC-SHA256(salt, IKM)."""
    return hmac.new(salt, ikm, hashlib.sha256).digest()


def hkdf_expand(prk: bytes, info: bytes, length: int) -> bytes:
    """RFC 5869 2.3: T(i) = HMAC(PRK, T(i-1) || info || i), OKM = first `length` bytes of T(1) T(2) ..."""
    if length > 255 * 32:
        raise ValueError("HKDF-SHA256 output is at most 8160 bytes")
    out, block, i = b"", b"", 1
    while len(out) < length:
        block = hmac.new(prk, block + info + bytes([i]), hashlib.sha256).digest()
        out += block
        i += 1
    return out[:length]


@dataclass(frozen=True)
class SessionKeys:
    sid: int
    nonce_m: bytes
    nonce_s: bytes
    forward: bytes  # master -> slave
    backward: bytes  # slave -> master

    @property
    def sid_hex(self) -> str:
        return f"{self.sid:016x}"


def derive_keys(ltk: bytes, sid: int, nonce_m: bytes, nonce_s: bytes) -> SessionKeys:
    """The session's two direction keys (module docstring)."""
    prk = hkdf_extract(nonce_m + nonce_s, ltk)
    s = struct.pack("<Q", sid)
    return SessionKeys(sid, nonce_m, nonce_s, hkdf_expand(prk, _INFO + b"forward " + s, 32),
                       hkdf_expand(prk, _INFO + b"backward " + s, 32))


class Handshake:
    """Encoder/decoder of handshake messages under the long-term key."""

    def __init__(self, ltk: bytes):
        self.codec = pk.Codec(ltk)

    def encode(self, mtype, sid, nonce_m, nonce_s, ta, tb, tc, t0, config: int = 0) -> bytes:
        body = HS_BODY.pack(pk.MAGIC, pk.VERSION, mtype, config, sid, nonce_m, nonce_s, ta, tb, tc, t0)
        return body + self.codec._tag(body)

    def decode(self, data, with_config: bool = False):
        """(type, sid, nonce_m, nonce_s, ta, tb, tc, t0) (and the sender's configuration word last
        if with_config) or a drop reason. Never raises; the tag is checked before any field is read."""
        try:
            if len(data) != HS_SIZE:
                return pk.size_reason(data) or "malformed"
            if not self.codec.tag_ok(data):
                # named for the counters only: a handshake header with a bad tag is "auth"
                if data[:3] == pk.MAGIC + bytes([pk.VERSION]) and data[3] in (HELLO, ACCEPT, CONFIRM) and not any(data[6:8]):
                    return "auth"
                return pk._diagnose(data)
            magic, version, mtype, config, sid, nm, ns, ta, tb, tc, t0 = HS_BODY.unpack_from(data, 0)
            if version != pk.VERSION:
                return "version"
            # the configuration word: axes - 1 in its low byte, the mode in the next, the rest 0
            if magic != pk.MAGIC or config >> 16 or mtype not in (HELLO, ACCEPT, CONFIRM) or sid == 0:
                return "malformed"
            if not all(math.isfinite(x) for x in (ta, tb, tc, t0)):
                return "malformed"
            msg = (mtype, sid, nm, ns, ta, tb, tc, t0)
            return msg + (config,) if with_config else msg
        except Exception:
            return "malformed"


class ClockEstimate:
    """Offset (peer clock - own clock) [s] and its uncertainty [s] from NTP samples (module docstring)."""

    def __init__(self, keep: int = CLOCK_SAMPLES):
        self.keep = keep
        self.samples: list[tuple[float, float]] = []  # (theta, delta), newest last
        self.count = 0
        self.offset = math.nan
        self.uncertainty = math.nan

    def add(self, ta: float, tb: float, tc: float, td: float) -> None:
        theta = 0.5 * ((tb - ta) + (tc - td))
        delta = (td - ta) - (tc - tb)
        if not (math.isfinite(theta) and math.isfinite(delta)) or delta < 0.0:
            return  # not a round trip (a clock went backwards, or a message was not ours)
        self.samples.append((theta, delta))
        del self.samples[:-self.keep]
        self.count += 1
        theta, delta = min(self.samples, key=lambda s: s[1])
        self.offset, self.uncertainty = theta, 0.5 * delta

    def report(self) -> dict:
        ok = math.isfinite(self.offset)
        return {"offset_s": self.offset if ok else None, "uncertainty_s": self.uncertainty if ok else None,
                "samples": self.count}


class Session:
    """One node's end of the session protocol (module docstring). `role`: "master" or "slave".

    Times are the node's local clock [s]; `t0` is its step-0 instant on it, `dt` the period."""

    def __init__(self, role: str, ltk: bytes, t0: float, dt: float, window_s: float = WINDOW_S,
                 sid: int | None = None, nonce: bytes | None = None, config: int = 0):
        self.role = role
        self.config = config  # this node's configuration word (config_word: axes, passivity mode)
        self.config_mismatch: str | None = None  # set when a peer of another configuration answered
        self.master = role == "master"
        self.ltk = bytes(ltk)
        self.hs = Handshake(ltk)
        self.t0, self.dt = t0, dt
        self.window_s = window_s
        self.keys: SessionKeys | None = None
        self.tx: pk.Codec | None = None
        self.rx: pk.Codec | None = None
        self.peer_t0 = math.nan
        self.clock = ClockEstimate()
        self.resyncs = 0  # sessions after the first (the receiver's newest sequence number is reset)
        self.peer_confirmed = False  # master: a data packet of the session came back
        self.last_hello = -math.inf
        self.hellos_sent = 0
        self.replies = 0
        if self.master:
            self.sid = sid if sid is not None else (secrets.randbits(63) | 1)
            self.nonce_m = nonce if nonce is not None else secrets.token_bytes(NONCE_LEN)
        self._pending: dict = {}  # slave: (sid, nonce_m) -> (nonce_s, peer t0)

    # --- keys ------------------------------------------------------------------------------------
    def install(self, keys: SessionKeys, peer_t0: float) -> None:
        """Use `keys` from now on (the handshake calls this; a test may install a known session)."""
        if self.keys is not None and keys != self.keys:
            self.resyncs += 1
        self.keys = keys
        fwd, bwd = pk.Codec(keys.forward), pk.Codec(keys.backward)
        self.tx, self.rx = (fwd, bwd) if self.master else (bwd, fwd)
        self.peer_t0 = peer_t0

    def step_limit(self, now: float) -> float:
        """The largest sequence number a data packet may carry at local time `now` (module docstring)."""
        if not math.isfinite(self.clock.offset) or not math.isfinite(self.peer_t0):
            return math.inf  # a session installed without a clock sample (tests)
        ahead = now + self.clock.offset + self.clock.uncertainty - self.peer_t0 + self.window_s
        return ahead / self.dt

    # --- master ----------------------------------------------------------------------------------
    def hello_due(self, now: float) -> bool:
        if not self.master:
            return False
        period = PROBE_S if self.peer_confirmed else HELLO_RETRY_S
        return now - self.last_hello >= period

    def hello(self, now: float) -> bytes:
        self.last_hello = now
        self.hellos_sent += 1
        return self.hs.encode(HELLO, self.sid, self.nonce_m, NO_NONCE, now, 0.0, 0.0, self.t0, self.config)

    # --- both ------------------------------------------------------------------------------------
    def on_handshake(self, data, t_recv: float, clock):
        """Handle one handshake-sized datagram received at local time t_recv. Returns (outcome,
        reply): outcome "handshake" or a drop reason; reply the datagram to send back (or None).
        `clock()` gives the local time for the reply's send stamp."""
        msg = self.hs.decode(data, with_config=True)
        if msg.__class__ is str:
            return msg, None
        mtype, sid, nm, ns, ta, tb, tc, t0, config = msg
        if config != self.config:
            # a peer of another dof / passivity mode: its payloads are not ours (module docstring)
            if self.config_mismatch is None:
                self.config_mismatch = (f"the peer runs {describe_config(config)}; this {self.role} node runs "
                                        f"{describe_config(self.config)} (both nodes need the same scenario)")
            reply = None
            if not self.master and mtype == HELLO and self.replies < REPLIES_PER_DRAIN:
                self.replies += 1  # tell the master our configuration: an ACCEPT that starts no session
                reply = self.hs.encode(ACCEPT, sid, nm, NO_NONCE, ta, t_recv, clock(), self.t0, self.config)
            return "config", reply
        budget = self.replies < REPLIES_PER_DRAIN  # a flood of (replayed) handshakes: answered up to a per-period budget
        if self.master:
            if mtype != ACCEPT:
                return "malformed", None  # the master's own messages reflected, or a slave's wrong type
            if sid != self.sid or nm != self.nonce_m:
                return "session", None  # an ACCEPT of another session (replayed)
            if self.keys is None or ns != self.keys.nonce_s:
                # the first answer, or a slave that lost its state (restarted) answering our sid
                self.install(derive_keys(self.ltk, sid, nm, ns), t0)
            self.clock.add(ta, tb, tc, t_recv)
            if not budget:
                return "handshake", None  # no CONFIRM now: the next HELLO's answer gets one
            self.replies += 1
            return "handshake", self.hs.encode(CONFIRM, sid, nm, ns, tc, t_recv, clock(), self.t0, self.config)
        if mtype == HELLO:
            if not budget:
                return "session", None  # beyond this period's answers (the master asks again)
            k = self.keys
            if k is not None and sid == k.sid and nm == k.nonce_m:
                ns = k.nonce_s  # a probe of the current session
            else:
                key = (sid, nm)
                if key not in self._pending:
                    self._pending[key] = (secrets.token_bytes(NONCE_LEN), t0)
                    while len(self._pending) > PENDING_MAX:
                        self._pending.pop(next(iter(self._pending)))
                ns = self._pending[key][0]
            self.replies += 1
            return "handshake", self.hs.encode(ACCEPT, sid, nm, ns, ta, t_recv, clock(), self.t0, self.config)
        if mtype == CONFIRM:
            k = self.keys
            if not (k is not None and (sid, nm, ns) == (k.sid, k.nonce_m, k.nonce_s)):
                p = self._pending.get((sid, nm))
                if p is None or p[0] != ns:
                    return "session", None  # echoes no nonce_s we chose: replayed or foreign
                del self._pending[(sid, nm)]
                self.install(derive_keys(self.ltk, sid, nm, ns), p[1])
            self.clock.add(ta, tb, tc, t_recv)
            return "handshake", None
        return "malformed", None  # an ACCEPT reflected to the slave

    def new_period(self) -> None:
        self.replies = 0

    def report(self) -> dict:
        k = self.keys
        return {"session_id": k.sid_hex if k else None, "established": k is not None, "resyncs": self.resyncs,
                "window_s": self.window_s, "peer_t0": self.peer_t0 if math.isfinite(self.peer_t0) else None,
                "clock_offset": self.clock.report(), "hellos_sent": self.hellos_sent}


class SessionBook:
    """The proxy's view: every session whose ACCEPT or CONFIRM it relayed (both carry sid and the
    two nonces; it holds the long-term key), the most recently used first, at most `keep`.

    The proxy cannot tell a replayed handshake from a new one, and need not: it relays a data
    packet that authenticates under any session it knows (a node rejects one of another session)
    and logs each with its session, so the merge takes the rows of the session the nodes used."""

    def __init__(self, ltk: bytes, keep: int = 4):
        self.ltk = bytes(ltk)
        self.hs = Handshake(ltk)
        self.keep = keep
        self.sids: list[str] = []  # every session learned, in order (the log's session column indexes it)
        self._mru: list[tuple[int, pk.Codec, pk.Codec]] = []  # (index into sids, forward, backward)
        self._known: dict = {}  # (sid, nonce_m, nonce_s) -> index into sids

    def learn(self, sid: int, nonce_m: bytes, nonce_s: bytes) -> int:
        key = (sid, nonce_m, nonce_s)
        idx = self._known.get(key)
        if idx is None:
            keys = derive_keys(self.ltk, sid, nonce_m, nonce_s)
            idx = len(self.sids)
            if idx >= 10_000:  # bounded even under a flood of distinct replayed handshakes
                self.sids.clear()
                self._known.clear()
                idx = 0
            self.sids.append(keys.sid_hex)
            self._known[key] = idx
            self._mru.insert(0, (idx, pk.Codec(keys.forward), pk.Codec(keys.backward)))
            del self._mru[self.keep:]
        return idx

    def add(self, keys: SessionKeys) -> int:
        """Know `keys` (tests; the handshake goes through learn)."""
        return self.learn(keys.sid, keys.nonce_m, keys.nonce_s)

    def decode(self, data, ptype: int):
        """(session index, Packet or reason) for a data datagram of type `ptype`; -1 if no known
        session's key authenticates it. Moves the matching session to the front."""
        j = 0 if ptype == pk.TYPE_FORWARD else 1
        i, res = pk.decode_any([e[1 + j] for e in self._mru], data, ptype)
        if i < 0:
            return -1, res
        e = self._mru[i]
        if i:
            self._mru.insert(0, self._mru.pop(i))
        return e[0], res
