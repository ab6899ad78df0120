"""The live view: `passivelink live ... --view [--view-port PORT]` serves the running session over
the Foxglove WebSocket protocol (`foxglove-sdk`; subprotocol foxglove.sdk.v1, the current name of
foxglove.websocket.v1), for Foxglove or Lichtblick (docs/live.md).

Two halves, so that nothing of it runs on a node's real-time thread beyond one queue put:

- ViewFeed, in each node process: every `every`-th period (decimation, default 20: 50 Hz at 1 kHz)
  the loop offers its row; `offer` copies the columns the view shows into a bounded queue with
  put_nowait and returns -- when the queue is full the sample is dropped and counted, the loop never
  waits. A daemon thread drains the queue and sends each sample as one UDP datagram to the server.
- ViewServer, in the `passivelink live` process (not real time): a thread receives the datagrams
  and logs each as JSON messages on one channel per signal group (trace/signal_groups.py: the same
  topics and field names as the MCAP export), holding that side's fields and `t` [s] (the period's
  time from step 0), SI units; NaN is sent as null.

Datagram: b"PLV1", side (u8: 0 master, 1 slave), period n (i64), then float64 values in the order of
view_columns(controller columns, side) -- both ends derive it from the controller, so no names travel.
"""

from __future__ import annotations

import math
import queue
import socket
import struct
import threading

import numpy as np

from ..core import layout as L
from ..trace.signal_groups import SIGNAL_GROUPS, field_name

MAGIC = b"PLV1"
_HEAD = struct.Struct("<4sBq")
SIDE_CODE = {"master": 0, "slave": 1}
DEFAULT_PORT = 8765  # Foxglove's default WebSocket port
VIEW_EVERY = 20  # periods per published sample (1 kHz / 20 = 50 Hz)
QUEUE_SAMPLES = 256  # about 5 s of samples at 50 Hz


def view_columns(columns: tuple[str, ...], side: str) -> tuple[str, ...]:
    """The grouped trace columns among `columns` that `side`'s node writes, in group order."""
    return tuple(c for g in SIGNAL_GROUPS for c in g.columns if c in columns and L.column_owner(c) == side)


class ViewFeed:
    """Node side: decimated rows into a bounded queue (real-time thread), sent by a daemon thread."""

    def __init__(self, address: tuple[str, int], node_columns: tuple[str, ...], side: str,
                 every: int = VIEW_EVERY, max_samples: int = QUEUE_SAMPLES):
        self.cols = view_columns(node_columns, side)
        self.idx = np.array([node_columns.index(c) for c in self.cols], dtype=np.int64)
        self.address, self.side_code, self.every = address, SIDE_CODE[side], int(every)
        self.queue: queue.Queue = queue.Queue(maxsize=max_samples)
        self.offered = self.dropped = self.sent = self.send_errors = 0
        self.next_n = 0  # the next period to offer: every `every` periods, skipped periods included
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.thread = threading.Thread(target=self._send, name=f"view-feed-{side}", daemon=True)
        self.thread.start()

    def offer(self, n: int, row: np.ndarray) -> None:
        """Called by the loop after period n: a row every `every` periods is queued; never blocks."""
        if n < self.next_n:
            return
        self.next_n = n + self.every
        self.offered += 1
        try:
            self.queue.put_nowait((n, row[self.idx]))  # fancy indexing copies: the row may change
        except queue.Full:
            self.dropped += 1

    def _send(self) -> None:
        while True:
            item = self.queue.get()
            if item is None:
                return
            n, values = item
            try:
                self.sock.sendto(_HEAD.pack(MAGIC, self.side_code, n) + values.tobytes(), self.address)
                self.sent += 1
            except OSError:
                self.send_errors += 1

    def close(self) -> None:
        try:
            self.queue.put(None, timeout=1.0)
        except queue.Full:
            pass
        self.thread.join(timeout=2.0)
        self.sock.close()

    def report(self) -> dict:
        return {"every": self.every, "offered": self.offered, "dropped_queue_full": self.dropped,
                "sent": self.sent, "send_errors": self.send_errors}


def json_schema(group) -> dict:
    """JSON Schema of a group's view message (every field optional: a message holds one side's)."""
    props = {"t": {"type": "number", "description": "time of the period from step 0 [s]"},
             "side": {"type": "string", "enum": list(SIDE_CODE)}}
    for c, f in zip(group.columns, group.fields):
        fld = L.TRACE.field(c)
        props[f] = {"type": ["number", "null"], "description": f"[{fld.unit or '-'}] {c}: {fld.doc}"}
    return {"type": "object", "title": group.msg.replace("/msg/", ".").replace("/", "."), "properties": props}


class ViewServer:
    """`passivelink live` side: a Foxglove WebSocket server fed by the nodes' ViewFeed datagrams."""

    def __init__(self, controller_columns: tuple[str, ...], dt_s: float, port: int = DEFAULT_PORT,
                 host: str = "127.0.0.1", name: str = "passivelink"):
        import foxglove  # lazy: the optional extra `view` (foxglove-sdk)

        self.dt = float(dt_s)
        self.ctx = foxglove.Context()
        self.server = foxglove.start_server(name=name, host=host, port=port, context=self.ctx)
        self.port = self.server.port
        self.groups = [g for g in SIGNAL_GROUPS if any(c in controller_columns for c in g.columns)]
        self.channels = {g.topic: foxglove.Channel(g.topic, schema=json_schema(g), context=self.ctx) for g in self.groups}
        self.layout = {}  # side code -> [(channel, [(field, index in the datagram's values)])]
        self.width = {}  # side code -> values per datagram
        for side, code in SIDE_CODE.items():
            cols = view_columns(controller_columns, side)
            per_group = [(self.channels[g.topic], [(field_name(c), cols.index(c)) for c in g.columns if c in cols])
                         for g in self.groups]
            self.layout[code] = [(ch, fields) for ch, fields in per_group if fields]
            self.width[code] = len(cols)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.2)
        self.received = self.published = self.bad = 0
        self._stop = threading.Event()
        self.thread = threading.Thread(target=self._serve, name="view-server", daemon=True)
        self.thread.start()

    @property
    def feed_address(self) -> str:
        """HOST:PORT the nodes send their samples to (`passivelink node --view-to`)."""
        host, port = self.sock.getsockname()[:2]
        return f"{host}:{port}"

    def _serve(self) -> None:
        while not self._stop.is_set():
            try:
                data = self.sock.recv(65536)
            except (socket.timeout, OSError):
                continue
            self.received += 1
            if len(data) < _HEAD.size:
                self.bad += 1
                continue
            magic, code, n = _HEAD.unpack_from(data)
            width = self.width.get(code)
            if magic != MAGIC or width is None or len(data) != _HEAD.size + 8 * width:
                self.bad += 1
                continue
            values = np.frombuffer(data, dtype=np.float64, offset=_HEAD.size)
            t = n * self.dt
            side = "master" if code == 0 else "slave"
            for channel, fields in self.layout[code]:
                msg = {"t": t, "side": side}
                for name, i in fields:
                    v = float(values[i])
                    msg[name] = v if math.isfinite(v) else None
                channel.log(msg)
                self.published += 1

    def close(self) -> dict:
        """Stop the server; returns its counts."""
        self._stop.set()
        self.thread.join(timeout=2.0)
        self.sock.close()
        self.server.stop()
        return {"port": self.port, "received": self.received, "published": self.published, "bad": self.bad}
