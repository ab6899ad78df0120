"""A trace as an MCAP file of ROS 2 messages (`passivelink export TRACE --to mcap`).

One topic per signal group (trace/signal_groups.py: /passivelink/positions, /forces, /energies,
/delays, ...), each message a `passivelink_msgs/msg/<Group>` (CDR, ROS 2 message definitions shipped
in trace/msg/, with std_msgs/Header) per control period, log time = t. The resolved scenario is
attached as `scenario.toml`; a metadata record `passivelink` holds the controller, source,
diverged flag, package version and each column's unit. Foxglove, Lichtblick and ROS 2 tools
(`ros2 bag info`, rosbags) read it; `read_mcap` reads it back.

Needs the optional extra `mcap` (mcap, mcap-ros2-support), imported when a file is written or read.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ..core.io import atomic_write
from .signal_groups import EXTRA, GROUPED, SIGNAL_GROUPS, field_name, full_msgdef, stamp

NEEDS = "the MCAP export needs the optional extra: pip install 'passivelink[mcap]' (mcap, mcap-ros2-support)"


class McapUnavailable(RuntimeError):
    pass


def _writer_class():
    try:
        from mcap_ros2.writer import Writer
    except ImportError:
        raise McapUnavailable(NEEDS) from None
    return Writer


def _units(trace) -> dict[str, str]:
    from ..core.layout import TRACE

    out = {}
    for c in trace.columns:
        try:
            out[c] = TRACE.field(c).unit or "-"
        except KeyError:  # a column a controller declared: its Field is on the controller
            f = next((f for f in trace.controller_info.extra_signals if f.name == c), None)
            out[c] = (f.unit or "-") if f else "?"
    return out


def write_mcap(trace, path: str | Path) -> Path:
    """Write `trace` to `path` (atomically). Returns the path."""
    from importlib.metadata import version  # not `from .. import __version__`: the root package imports the API

    from ..scenario.loader import to_toml

    __version__ = version("passivelink")

    Writer = _writer_class()
    t = trace.t
    log_ns = np.round(t * 1e9).astype(np.int64)
    present = [g for g in SIGNAL_GROUPS if any(c in trace.columns for c in g.columns)]
    extra_cols = [c for c in trace.columns if c not in GROUPED]

    def column(c):
        return trace[c] if c in trace.columns else np.full(len(t), np.nan)

    def write(tmp):
        with open(tmp, "wb") as f, Writer(f) as w:
            w.add_attachment(create_time=0, log_time=0, name="scenario.toml", media_type="application/toml",
                             data=to_toml(trace.scenario).encode())
            w.add_metadata("passivelink", {
                "format": "1", "passivelink": __version__, "controller": trace.controller,
                "source": trace.source, "diverged": json.dumps(bool(trace.diverged)),
                "scenario": trace.scenario.name, "units": json.dumps(_units(trace)),
                "topics": json.dumps({g.topic: list(g.columns) for g in present}),
                "info": json.dumps(trace.info, default=str)})
            for g in present:
                schema = w.register_msgdef(g.msg, full_msgdef(g))
                cols = [column(c).tolist() for c in g.columns]
                names = g.fields
                for i, ns in enumerate(log_ns.tolist()):
                    msg = {"header": {"stamp": stamp(t[i]), "frame_id": ""}}
                    for name, col in zip(names, cols):
                        msg[name] = col[i]
                    w.write_message(g.topic, schema, msg, log_time=ns, publish_time=ns, sequence=i)
            if extra_cols:
                schema = w.register_msgdef(EXTRA.msg, full_msgdef(EXTRA))
                cols = [column(c).tolist() for c in extra_cols]
                for i, ns in enumerate(log_ns.tolist()):
                    w.write_message(EXTRA.topic, schema, {"header": {"stamp": stamp(t[i]), "frame_id": ""},
                                                         "names": list(extra_cols), "values": [c[i] for c in cols]},
                                    log_time=ns, publish_time=ns, sequence=i)

    return atomic_write(Path(path), write)


def read_mcap(path: str | Path) -> tuple[dict[str, np.ndarray], dict, dict[str, bytes]]:
    """(columns, metadata, attachments) of an MCAP written by write_mcap: every trace column
    (t from the log times) decoded from the messages, the `passivelink` metadata record, and the
    attachments by name."""
    try:
        from mcap.reader import make_reader
        from mcap_ros2.decoder import DecoderFactory
    except ImportError:
        raise McapUnavailable(NEEDS) from None
    cols: dict[str, list] = {}
    t: dict[str, list] = {}
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        meta = next((dict(m.metadata) for m in reader.iter_metadata() if m.name == "passivelink"), {})
        attachments = {a.name: a.data for a in reader.iter_attachments()}
        topics = json.loads(meta.get("topics", "{}"))
        for _, channel, message, decoded in reader.iter_decoded_messages(log_time_order=False):
            t.setdefault(channel.topic, []).append(message.log_time / 1e9)
            if channel.topic == EXTRA.topic:
                for name, v in zip(decoded.names, decoded.values):
                    cols.setdefault(name, []).append(v)
                continue
            for c in topics.get(channel.topic, []):
                cols.setdefault(c, []).append(getattr(decoded, field_name(c)))
    out = {c: np.array(v, dtype=float) for c, v in cols.items()}
    if t:
        out["t"] = np.array(next(iter(t.values())))
    return out, meta, attachments
