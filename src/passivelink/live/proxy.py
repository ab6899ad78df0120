"""User-space UDP impairment proxy: the simulator's channel models applied to real datagrams.

Kernel netem is often unavailable (it is on these machines), so the relay does it in user space:
each leg receives datagrams on one socket, gives each a fate from a channel model of
scenario/config.py (`Link`: delay distribution, time-varying delay, trace replay, Bernoulli or
Gilbert-Elliott burst loss) and sends it on at receive time + delay, dropping what the model loses
or what is delayed beyond `channel.max_delay_s` (as the simulator's buffers do).

Which delay? Packet seq k gets entry k of the per-packet delays the simulator uses for the same
scenario and seed (channel/models.link_delays, streams 1 forward / 2 backward): a live run and a
simulated run then see the same delays and the same losses, packet for packet. The proxy holds
the nodes' key and authenticates every datagram before it reads the sequence number (packets.py):
a datagram that does not decode as a packet of the leg's type is dropped, counted by reason
(`rejected` in the report) and neither logged nor relayed, so no unauthenticated byte reaches the
delay schedule, the log or the next hop. Delays are sampled in chunks of `chunk` packets; chunk 0
is exactly link_delays(...) for the scenario's duration, later chunks (runs longer than the scenario) come from independent
streams [seed, stream, 0|1, chunk] with the same models (a Gilbert-Elliott chain restarts good).

Sessions. The data packets are tagged with per-session keys (live/session.py). The proxy holds the
long-term key: it authenticates the handshake messages, learns each session's keys from the ACCEPT
(backward leg) or CONFIRM (forward leg) it relays, and relays every handshake message at once,
outside the channel model, so the nodes' clock-offset samples measure the network, not the
emulated delay. A data packet is scheduled if it authenticates under a session it learned (the
few most recently used, SessionBook); its log row names the session, and the merge keeps the rows
of the session the nodes used.

An outage window (`outage`: start, duration, on the proxy's clock from its start instant) drops
every datagram that arrives during it, as if the cable were pulled there (datagrams already in
flight are still delivered): the watchdog test uses it.

The proxy logs every authenticated datagram (leg, seq, receive time, target delay, send time,
fate) and writes the log as Parquet when it stops (SIGINT/SIGTERM or `duration`). The log is
bounded: each leg keeps its newest `log_rows` rows (LogRing, 64 bytes a row in one float64 array;
default LOG_ROWS_DEFAULT) and counts the older ones it dropped; the report's fate counts are
counters over every datagram, whatever the log kept.
"""

from __future__ import annotations

import heapq
import json
import math
import select
import socket
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..channel.models import STREAMS, link_delays  # numpy only: the proxy starts without Numba
from ..scenario import config as cfg
from . import packets as pk
from .clock import clock, set_timer_slack, start_time_from_unix, summary, try_realtime
from .session import ACCEPT, CONFIRM, HELLO, HS_SIZE, SessionBook
from .signals import stop_on_signals

FATE_RELAYED = 0
FATE_LOST = 1  # the loss model dropped it
FATE_TOO_LATE = 2  # delay beyond channel.max_delay_s
FATE_OUTAGE = 3  # inside the outage window
FATE_PENDING = 4  # still held when the proxy stopped
FATE_NAMES = ("relayed", "lost", "too_late", "outage", "pending")
# Why the proxy drops a datagram before it gets a fate: the receivers' reasons (packets.py), except
# "stale" -- reordering and duplicates are the receiving node's business, the proxy relays them.
# "ahead" and "session" are judged by the nodes, which know the sender's step clock and the
# session they chose (live/session.py).
REJECT_REASONS = tuple(r for r in pk.DROP_REASONS if r not in ("stale", "ahead", "session"))
# session: index into the report's "sessions" (the session ids the proxy learned, in order)
LOG_COLUMNS = ("leg", "index", "seq", "t_recv", "delay_target", "t_sent", "fate", "session")
# Rows each leg keeps: 1e6 rows are ~17 min of packets at 1 kHz and at most 64 MB. Before the
# bound the log was a list of Python lists, ~220 B per datagram and unbounded: a long run, or a
# flood of (authenticated) datagrams, grew the proxy without limit.
LOG_ROWS_DEFAULT = 1_000_000


class LogRing:
    """The newest `capacity` rows of one leg's log (LOG_COLUMNS as float64), oldest first.

    Storage grows by doubling up to `capacity` and then wraps; `written` counts every row ever
    appended, `dropped` the ones overwritten. A row is addressed by its number (append's result):
    `update` of a row already overwritten does nothing."""

    def __init__(self, capacity: int = LOG_ROWS_DEFAULT):
        if isinstance(capacity, bool) or not isinstance(capacity, (int, np.integer)) or capacity < 1:
            raise ValueError(f"log rows {capacity!r}: must be an integer >= 1")
        self.capacity = int(capacity)
        self._a = np.empty((min(self.capacity, 4096), len(LOG_COLUMNS)))
        self.written = 0

    def append(self, row) -> int:
        """Store one row (a sequence of len(LOG_COLUMNS) numbers); returns its number."""
        i = self.written
        if i < self.capacity and i == self._a.shape[0]:
            grown = np.empty((min(self.capacity, 2 * i), self._a.shape[1]))
            grown[:i] = self._a
            self._a = grown
        self._a[i % self.capacity] = row
        self.written = i + 1
        return i

    def update(self, i: int, t_sent: float, fate: int) -> None:
        """Set the send time and fate of row number i, if it is still kept."""
        if self.written - i <= self.capacity:
            r = self._a[i % self.capacity]
            r[5] = t_sent
            r[6] = fate

    @property
    def dropped(self) -> int:
        return max(0, self.written - self.capacity)

    def settled_until(self, start: int) -> int:
        """The first row number >= start whose fate is still pending (or `written`): rows before
        it are final and can go to disk. Rows already overwritten count as settled."""
        i = max(start, self.written - self.capacity)
        if i >= self.written:
            return self.written
        pending = np.flatnonzero(self._a[np.arange(i, self.written) % self.capacity, 6] == FATE_PENDING)
        return i + int(pending[0]) if pending.size else self.written

    def rows(self, start: int, stop: int) -> np.ndarray:
        """Rows number start..stop-1 that are still kept (oldest first, a copy)."""
        start = max(start, self.written - self.capacity)
        if stop <= start:
            return np.zeros((0, self._a.shape[1]))
        idx = np.arange(start, stop) % self.capacity
        return self._a[idx]

    def __len__(self) -> int:
        return min(self.written, self.capacity)

    def array(self) -> np.ndarray:
        """The kept rows, oldest first (a copy)."""
        if self.written <= self.capacity:
            return self._a[:self.written].copy()
        k = self.written % self.capacity
        return np.concatenate((self._a[k:], self._a[:k]))


class DelaySchedule:
    """Per-packet delay [s] (NaN = lost) of one direction, by packet index, sampled in chunks."""

    def __init__(self, link: cfg.Link, seed: int, stream: int, dt: float, chunk: int, max_delay_s: float):
        # numpy seeds with non-negative integers only; refused here, not at the first packet
        if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
            raise ValueError(f"seed {seed!r}: must be an integer >= 0")
        self.link, self.seed, self.stream, self.dt = link, seed, stream, dt
        self.chunk = max(1, int(chunk))
        self.max_delay_s = max_delay_s
        self._cache: dict[int, np.ndarray] = {}

    def _sample(self, c: int) -> np.ndarray:
        return link_delays(self.link, self.seed, self.stream, self.chunk, self.dt, chunk=c)

    def delay(self, index: int) -> float:
        c, i = divmod(index, self.chunk)
        arr = self._cache.get(c)
        if arr is None:
            if len(self._cache) >= 4:  # keep a few chunks: reordering straddles chunk edges
                self._cache.pop(next(iter(self._cache)))
            arr = self._cache[c] = self._sample(c)
        return float(arr[i])


@dataclass
class Leg:
    """One direction: authenticated packets of type `ptype` arriving on `sock` go to `to` after the
    schedule's delay; everything else is counted in `rejected` by reason and dropped."""

    name: str
    sock: socket.socket
    to: tuple
    schedule: DelaySchedule
    book: SessionBook  # the session keys (shared by the legs of one proxy)
    ptype: int = pk.TYPE_FORWARD
    received: int = 0  # datagrams read from the socket, rejected ones included
    rejected: dict = field(default_factory=lambda: {r: 0 for r in REJECT_REASONS})
    log: LogRing = field(default_factory=LogRing)  # the newest rows [leg, index, seq, t_recv, delay, t_sent, fate]
    fates: list = field(default_factory=lambda: [0] * len(FATE_NAMES))  # every datagram's fate, counted
    handshakes: int = 0  # handshake messages relayed (at once: no channel model, see the module docstring)
    handshakes_outage: int = 0  # ... and dropped in the outage window

    @property
    def handshake_types(self) -> tuple:
        return (HELLO, CONFIRM) if self.ptype == pk.TYPE_FORWARD else (ACCEPT,)


class Proxy:
    def __init__(self, legs: list[Leg], outage: tuple[float, float] | None = None, duration_s: float | None = None,
                 stream_path: str | Path | None = None, flush_s: float = 1.0):
        self.legs = legs
        # the log goes to disk as it settles (stream.py), about every flush_s: a proxy killed outright
        # leaves its log up to the last flush; `save` turns the stream into the Parquet log
        self.stream = None
        if stream_path is not None:
            from .stream import RowStream  # lazy: pyarrow, once, before 'ready'

            self.stream = RowStream(stream_path, LOG_COLUMNS, {"legs": [leg.name for leg in legs], "fates": FATE_NAMES})
        self.flush_s = flush_s
        self._streamed = [0] * len(legs)  # per leg: rows before this number are on disk
        self.book = legs[0].book
        for leg in legs:  # one view of the sessions: the forward leg sees CONFIRM, the backward ACCEPT
            leg.book = self.book
        self.outage = outage
        self.duration_s = duration_s
        self.stop_reason = None
        self._heap: list = []
        self._n = 0

    def install_signal_handlers(self):
        stop_on_signals(self)

    def _receive(self, li: int, now: float) -> None:
        leg = self.legs[li]
        in_outage = self.outage is not None and self.outage[0] <= now - self.t0 < self.outage[0] + self.outage[1]
        for _ in range(4096):
            try:
                data = leg.sock.recv(65536)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                return
            leg.received += 1
            if len(data) == HS_SIZE:
                self._handshake(leg, data, in_outage)
                continue
            session, pkt = self.book.decode(data, leg.ptype)
            if pkt.__class__ is str:
                leg.rejected[pkt] += 1
                continue
            index = seq = pkt.seq  # authenticated and at most pk.MAX_SEQ
            d = leg.schedule.delay(index)
            if in_outage:
                fate = FATE_OUTAGE
            elif d != d:
                fate = FATE_LOST
            elif d > leg.schedule.max_delay_s:
                fate = FATE_TOO_LATE
            else:
                fate = FATE_PENDING
            row = leg.log.append((li, index, seq, now - self.t0, d, math.nan, fate, session))
            leg.fates[fate] += 1
            if fate == FATE_PENDING:
                self._n += 1
                heapq.heappush(self._heap, (now + d, self._n, li, data, row))

    def _handshake(self, leg: Leg, data: bytes, in_outage: bool) -> None:
        """A handshake message (tagged with the long-term key): learn the session it names and relay it
        at once, unless the cable is 'pulled' (outage)."""
        msg = self.book.hs.decode(data)
        if msg.__class__ is str:
            leg.rejected[msg] += 1
            return
        mtype, sid, nonce_m, nonce_s = msg[:4]
        if mtype not in leg.handshake_types:
            leg.rejected["malformed"] += 1  # wrong direction (a reflected handshake)
            return
        if mtype != HELLO:
            self.book.learn(sid, nonce_m, nonce_s)
        if in_outage:
            leg.handshakes_outage += 1
            return
        try:
            leg.sock.sendto(data, leg.to)
        except OSError:
            pass
        leg.handshakes += 1

    def _release(self, now: float) -> None:
        heap = self._heap
        while heap and heap[0][0] <= now:
            _, _, li, data, row = heapq.heappop(heap)
            leg = self.legs[li]
            try:
                leg.sock.sendto(data, leg.to)
            except OSError:
                pass  # the receiver is gone; the datagram is lost, as on a network
            leg.log.update(row, clock() - self.t0, FATE_RELAYED)
            leg.fates[FATE_PENDING] -= 1
            leg.fates[FATE_RELAYED] += 1

    def run(self, start_at_unix: float | None = None, rt_priority: int = 0) -> dict:
        """Relay until a signal or the duration. The clock origin is the start instant."""
        set_timer_slack(1)
        self.scheduling = try_realtime(rt_priority)
        self.t0 = start_time_from_unix(start_at_unix)
        self._last_flush = clock()
        socks = [leg.sock for leg in self.legs]
        index = {s.fileno(): i for i, s in enumerate(socks)}
        while self.stop_reason is None:
            now = clock()
            if self.duration_s is not None and now - self.t0 >= self.duration_s:
                self.stop_reason = "duration"
                break
            timeout = 0.05 if not self._heap else min(0.05, max(0.0, self._heap[0][0] - now))
            try:
                ready, _, _ = select.select(socks, [], [], timeout)
            except InterruptedError:
                continue
            now = clock()
            for s in ready:
                self._receive(index[s.fileno()], now)
            self._release(clock())
            if self.stream is not None and clock() - self._last_flush >= self.flush_s:
                self._flush(final=False)
        if self.stream is not None:
            self._flush(final=True)
            self.stream.close()
        return self.report()

    def _flush(self, final: bool) -> None:
        """Settled log rows of every leg to the stream (at the end: every row, pending ones included)."""
        self._last_flush = clock()
        for li, leg in enumerate(self.legs):
            start = self._streamed[li]
            stop = leg.log.written if final else leg.log.settled_until(start)
            if stop > start:
                self.stream.append(leg.log.rows(start, stop))
                self._streamed[li] = stop

    def log_array(self) -> np.ndarray:
        """The kept log rows of every leg (LOG_COLUMNS), leg by leg, each oldest first."""
        return np.concatenate([leg.log.array() for leg in self.legs]).reshape(-1, len(LOG_COLUMNS))

    def report(self) -> dict:
        """Per leg: datagrams received, rejected by reason, packets taken ("datagrams") and their
        fates (counters over all of them), log rows dropped by the bound, and the release
        lateness over the rows the log kept."""
        legs = {}
        for li, leg in enumerate(self.legs):
            a = leg.log.array()
            fates = {FATE_NAMES[f]: leg.fates[f] for f in range(len(FATE_NAMES))}
            sent = a[a[:, 6] == FATE_RELAYED]
            lateness = sent[:, 5] - (sent[:, 3] + sent[:, 4])
            legs[leg.name] = {"received": leg.received, "rejected": dict(leg.rejected), "datagrams": leg.log.written,
                              **fates, "log_rows_dropped": leg.log.dropped, "release_late_s": summary(lateness),
                              "handshakes": leg.handshakes, "handshakes_outage": leg.handshakes_outage}
        return {"stopped_by": self.stop_reason, "outage": self.outage, "legs": legs, "sessions": list(self.book.sids),
                "scheduling": getattr(self, "scheduling", "normal scheduling")}

    def save(self, path: str | Path, report: dict | None = None) -> Path:
        """Parquet log (columns LOG_COLUMNS; times on the proxy clock from its start instant), with
        page checksums and the sha256 of its metadata, column names and types and row count
        (LOG_DIGEST_KEY): read_proxy_log / open_proxy_log verify both."""
        meta = {"legs": [leg.name for leg in self.legs], "fates": FATE_NAMES, "report": report or self.report()}
        if self.stream is not None:  # every row the run logged, from disk (memory: one batch)
            from .stream import remove_quietly, stream_to_parquet

            p = stream_to_parquet(self.stream.path, path, meta, key=LOG_META_KEY, digest_key=LOG_DIGEST_KEY)
            remove_quietly(self.stream.path)
            return p
        # lazy: pyarrow (~0.1-0.3 s) once the proxy stops, not while it starts up and relays
        import pyarrow as pa

        from ..core.io import footer_digest, write_parquet
        from ..trace.arrow import numeric_array  # pa.table of NumPy columns would import pandas (~0.25 s)

        arr = self.log_array()
        table = pa.table({c: numeric_array(pa, arr[:, i]) for i, c in enumerate(LOG_COLUMNS)})
        meta_bytes = json.dumps(meta).encode()
        table = table.replace_schema_metadata({LOG_META_KEY: meta_bytes,
                                               LOG_DIGEST_KEY: footer_digest(meta_bytes, table.schema, table.num_rows).encode()})
        return write_parquet(Path(path), table)


LOG_META_KEY = b"passivelink-proxy"
LOG_DIGEST_KEY = b"passivelink-proxy.sha256"


class ProxyLogError(ValueError):
    """A file that is not a readable, intact proxy log; the message (one line) names it and says why."""


def open_proxy_log(path: str | Path, what: str = "proxy log"):
    """(rows, metadata) of a proxy log: `rows` a live.merge.ParquetRows to read it in batches (page
    checksums verified as they are read), the metadata checked against its sha256 now."""
    from ..core.io import footer_digest
    from ..trace.trace import TraceError
    from .parquet_rows import ParquetRows

    where = f"{what} {str(path)!r}"
    try:
        rows = ParquetRows(path, where)
    except TraceError as exc:
        raise ProxyLogError(str(exc)) from None
    md = rows.schema.metadata or {}
    if LOG_META_KEY not in md:
        raise ProxyLogError(f"{where}: not a passivelink proxy log (no proxy metadata)")
    try:
        digest = footer_digest(md[LOG_META_KEY], rows.schema, rows.num_rows)
    except UnicodeDecodeError:
        raise ProxyLogError(f"{where}: corrupt (a column name is not UTF-8)") from None
    if md.get(LOG_DIGEST_KEY) != digest.encode():
        raise ProxyLogError(f"{where}: corrupt or not written by this passivelink (its metadata, column names or row "
                            f"count do not match their sha256)")
    try:
        meta = json.loads(md[LOG_META_KEY])
    except ValueError:
        raise ProxyLogError(f"{where}: corrupt proxy metadata (not JSON)") from None
    if not isinstance(meta, dict) or tuple(rows.columns) != LOG_COLUMNS:
        raise ProxyLogError(f"{where}: not a proxy log (columns {', '.join(LOG_COLUMNS)} expected)")
    return rows, meta


def read_proxy_log(path: str | Path) -> tuple[np.ndarray, dict]:
    """(log array with LOG_COLUMNS, metadata) of a proxy log written by Proxy.save, verified
    (open_proxy_log; a ProxyLogError if it is not intact)."""
    from ..trace.trace import TraceError

    rows, meta = open_proxy_log(path)
    try:
        parts = list(rows.batches(LOG_COLUMNS))
    except TraceError as exc:
        raise ProxyLogError(str(exc)) from None
    arr = np.concatenate(parts) if parts else np.zeros((0, len(LOG_COLUMNS)))
    return arr.reshape(-1, len(LOG_COLUMNS)), meta


def make_leg(name: str, direction: str, sock: socket.socket, to: tuple, sc: cfg.Scenario, key: bytes,
             seed: int | None = None, log_rows: int = LOG_ROWS_DEFAULT) -> Leg:
    """A leg applying the scenario's channel.<direction> model, seeded as the simulator is, to the
    packets of that direction authenticated with `key` (the nodes' shared key); its log keeps the
    newest `log_rows` rows."""
    link = sc.channel.forward if direction == "forward" else sc.channel.backward
    sched = DelaySchedule(link, sc.simulation.seed if seed is None else seed, STREAMS[direction],
                          sc.simulation.dt_s, sc.n_steps, sc.channel.max_delay_s)
    ptype = pk.TYPE_FORWARD if direction == "forward" else pk.TYPE_BACKWARD
    return Leg(name=name, sock=sock, to=to, schedule=sched, book=SessionBook(key), ptype=ptype, log=LogRing(log_rows))
