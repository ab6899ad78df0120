"""Merging node traces from their files, in row batches: memory O(batch), whatever the run's length.

`merge_node_files` writes the merged live trace (the columns and values of orchestrate.merge_traces,
which merges Traces in memory) batch by batch: it reads `batch_rows` rows of each node file at a
time (Parquet row batches, page checksums verified), builds those rows of the merged trace and
appends them to the output Parquet file (ParquetWriter, page checksums, the trace's metadata and
sha256 digest as Trace.to_parquet writes them, so read_trace reads and verifies it). What it holds
besides a batch is proportional to the run only in the proxy's applied delays (8 B a packet and
leg). tests/test_live_merge.py checks that the result equals merge_traces on real node traces.

Row matching. Row k of the merged trace pairs master row k with slave row k + d. With
match="steps", d = 0: both nodes started step 0 at the same instant (one host; or two machines
whose wall clocks agree, the --start-at rendezvous). With match="time", d comes from the nodes'
clock-offset estimates (live/session.py, NTP-style, recorded per row with its uncertainty):
slave step j happens at master-clock time t0_s + j dt - (clock_s - clock_m), so the slave step at
the instant of master step k is j = k + (t0_m - t0_s + offset) / dt. d is that shift rounded to
whole periods when it is larger than the estimate's uncertainty + dt/2 (else 0: rows within one
period of each other are as well matched as the estimate can tell). The rows before the first pair
are dropped, so the merged trace's time column (the master's) then starts at a dt, a > 0.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..controllers import get_controller
from ..core import layout as L
from ..core.io import atomic_write, footer_digest
from ..trace.trace import _DIGEST_KEY, _META_KEY, Trace, TraceError, checked_file
from .parquet_rows import BATCH_ROWS, ParquetRows

MATCHES = ("steps", "time")
# the nodes' bookkeeping, appended to the trace's columns with the suffix of its node
EXTRA_COLUMNS = ("watchdog_m", "watchdog_s", "gain_m", "gain_s", "ran_m", "ran_s", "late_m", "late_s",
                 "limited_m", "limited_s", "peer_hold_m", "peer_hold_s", "rx_seq_m", "rx_seq_s",
                 "clock_offset_m", "clock_offset_s", "clock_unc_m", "clock_unc_s")
_EXTRA_NODE = ("watchdog", "gain", "ran", "late", "limited", "peer_hold", "rx_seq", "clock_offset", "clock_unc")
AGES = ("clock", "steps", "offset")


def run_columns(controller: str, sc) -> tuple[str, ...]:
    """The trace columns of a run of `controller` on scenario `sc`: its passivity mode's variant on
    simulation.dof axes (the columns simulate() writes; x_m.0 ... on n axes)."""
    return get_controller(controller).for_mode(sc.passivity.mode).columns_for(sc.simulation.dof)


def session_index(proxy_sessions: list | None, node_info: dict) -> int | None:
    """Index of the node's session among the proxy's learned ones, or None (count every row)."""
    sid = ((node_info or {}).get("session") or {}).get("session_id")
    if not proxy_sessions or sid not in proxy_sessions:
        return None
    return len(proxy_sessions) - 1 - proxy_sessions[::-1].index(sid)  # the last time it was learned


class _RowReader:
    """Consecutive row ranges of a ParquetRows' batches: skip(n), take(n)."""

    def __init__(self, rows: ParquetRows, columns, batch_rows: int):
        self._it = rows.batches(columns, batch_rows)
        self._buf = np.zeros((0, len(columns)))

    def take(self, n: int) -> np.ndarray:
        parts, need = [], n
        while need > 0:
            if self._buf.shape[0] == 0:
                self._buf = next(self._it)
            part, self._buf = self._buf[:need], self._buf[need:]
            parts.append(part)
            need -= part.shape[0]
        return parts[0] if len(parts) == 1 else np.concatenate(parts)

    def skip(self, n: int) -> None:
        while n > 0:
            n -= self.take(min(n, BATCH_ROWS)).shape[0]


class NodeFile(ParquetRows):
    """A node trace (node.py's <side>.parquet), its metadata checked as read_trace checks a trace."""

    def __init__(self, path: str | Path, what: str = "trace"):
        where = f"{what} {str(path)!r}"
        super().__init__(path, where)
        meta, self.scenario, _ = checked_file(self.schema, self.num_rows, where)
        self.controller = meta["controller"]
        self.diverged = meta["diverged"]
        self.source = meta.get("source", "simulation")
        self.info = meta.get("info", {})

    def column(self, name: str) -> np.ndarray:
        """One whole column (for the small per-run facts: the clock-offset estimates)."""
        return np.concatenate([b[:, 0] for b in self.batches([name])] or [np.zeros(0)])


@dataclass
class RowMatch:
    """Master row k pairs with slave row k + shift_steps (see the module docstring)."""

    match: str
    shift_steps: int = 0
    skew_s: float | None = None  # slave step 0 minus master step 0, in real time [s], as estimated
    uncertainty_s: float | None = None
    details: dict = field(default_factory=dict)

    def as_dict(self) -> dict:
        return {"match": self.match, "shift_steps": self.shift_steps, "skew_s": self.skew_s,
                "uncertainty_s": self.uncertainty_s}


def best_offset(master: NodeFile, slave: NodeFile) -> tuple[float, float] | None:
    """(clock_s - clock_m [s], its uncertainty [s]): the estimate with the smallest uncertainty on
    any row of either node (the slave's, of clock_m - clock_s, with its sign turned), or None."""
    best = None
    for nf, sign in ((master, 1.0), (slave, -1.0)):
        if "clock_offset" not in nf.columns or "clock_unc" not in nf.columns:
            continue
        for b in nf.batches(["clock_offset", "clock_unc"]):
            ok = np.isfinite(b[:, 0]) & np.isfinite(b[:, 1])
            if ok.any():
                i = int(np.argmin(np.where(ok, b[:, 1], np.inf)))
                if best is None or b[i, 1] < best[1]:
                    best = (sign * float(b[i, 0]), float(b[i, 1]))
    return best


def row_match(master: NodeFile, slave: NodeFile, match: str, dt: float) -> RowMatch:
    if match not in MATCHES:
        raise ValueError(f"match {match!r}: expected one of {', '.join(MATCHES)}")
    if match == "steps":
        return RowMatch("steps")
    est = best_offset(master, slave)
    t0_m, t0_s = master.info.get("t0_monotonic"), slave.info.get("t0_monotonic")
    if est is None or t0_m is None or t0_s is None:
        raise ValueError("matching rows by time needs both nodes' t0 and a clock-offset estimate "
                         "(node traces of this passivelink)")
    offset, unc = est
    x = t0_m - t0_s + offset  # [s]: the slave step at master step k is k + x / dt
    shift = int(round(x / dt)) if abs(x) > unc + 0.5 * dt else 0
    return RowMatch("time", shift, skew_s=-x, uncertainty_s=unc)


def _applied_delays_streamed(log: ParquetRows, n_fwd: int, n_bwd: int, session: int | None):
    """applied_delays (orchestrate.py) of both legs, reading the proxy log in batches: delay the
    proxy applied to packet k (send - receive), NaN if not relayed; the first datagram of a seq counts."""
    from .proxy import FATE_RELAYED, LOG_COLUMNS

    outs = [np.full(n_fwd, np.nan), np.full(n_bwd, np.nan)]
    seen = [np.zeros(n_fwd, dtype=bool), np.zeros(n_bwd, dtype=bool)]
    for b in log.batches(LOG_COLUMNS):
        for leg in (0, 1):
            out, done = outs[leg], seen[leg]
            keep = (b[:, 0] == leg) & (b[:, 2] >= 0) & (b[:, 2] < out.shape[0])
            if session is not None:
                keep &= b[:, 7] == session
            rows = b[keep]
            seq = rows[:, 2].astype(np.int64)
            _, first = np.unique(seq, return_index=True)
            rows, seq = rows[first], seq[first]
            new = ~done[seq]
            rows, seq = rows[new], seq[new]
            done[seq] = True
            ok = rows[:, 6] == FATE_RELAYED
            out[seq[ok]] = rows[ok, 5] - rows[ok, 3]
    return outs


@dataclass
class MergeSummary:
    path: Path
    rows: int
    diverged: bool
    scenario: object
    controller: str
    columns: tuple
    row_match: RowMatch


def merge_node_files(master: NodeFile, slave: NodeFile, out_path: str | Path, proxy_log: ParquetRows | None = None,
                     info: dict | None = None, ages: str = "clock", proxy_sessions: list | None = None,
                     match: str = "steps", batch_rows: int = BATCH_ROWS, sc=None, controller: str | None = None) -> MergeSummary:
    """The merged live trace of two node files (and the proxy's log), written to out_path batch by
    batch (atomically). Columns, values and metadata as merge_traces + Trace.to_parquet."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    from ..trace.arrow import numeric_array
    from ..trace.units import column_info
    if ages not in AGES:
        raise ValueError(f"ages {ages!r}: expected one of {', '.join(AGES)}")
    sc = sc or master.scenario
    controller = controller or master.controller
    dt = sc.simulation.dt_s
    rm = row_match(master, slave, match, dt)
    d = rm.shift_steps
    a = max(0, -d)  # the first master row with a slave row at its instant
    n = max(0, min(master.num_rows - a, slave.num_rows - a - d))
    columns = run_columns(controller, sc) + EXTRA_COLUMNS
    col = {c: i for i, c in enumerate(columns)}
    c_t1, c_t2, c_dfw, c_dbw = (col[c] for c in ("T1", "T2", "delay_fwd", "delay_bwd"))
    own = columns[:len(columns) - len(EXTRA_COLUMNS)]
    m_cols, s_cols = [], []  # (merged index, source column) read from each node
    for i, name in enumerate(own):
        owner = L.column_owner(name) if L.base_column(name) in L.TRACE else \
            ("master" if name in master.columns else "slave")
        (s_cols if owner == "slave" else m_cols).append((i, name))
    for name in _EXTRA_NODE:
        m_cols.append((col[name + "_m"], name))
        s_cols.append((col[name + "_s"], name))
    m_names = [c for _, c in m_cols] + ["rx_seq", "clock_offset"]
    s_names = [c for _, c in s_cols] + ["rx_seq", "clock_offset"]
    delays = None
    if proxy_log is not None and proxy_log.num_rows:
        session = session_index(proxy_sessions, master.info)
        delays = _applied_delays_streamed(proxy_log, a + n, a + d + n, session)
    info = dict(info or {})
    if match == "time":
        info["row_match"] = rm.as_dict()
    diverged = bool(master.diverged or slave.diverged)
    meta_tr = Trace(array=np.zeros((0, len(columns))), scenario=sc, controller=controller, diverged=diverged,
                    source="live", columns=columns, info=info)
    cinfo = column_info(columns, controller)
    schema = pa.schema([pa.field(c, pa.float64(), metadata={b"unit": cinfo[c][0].encode(),
                                                            b"description": cinfo[c][1].encode()}) for c in columns])
    meta = json.dumps(meta_tr.meta()).encode()
    schema = schema.with_metadata({_META_KEY: meta, _DIGEST_KEY: footer_digest(meta, schema, n).encode()})

    def write(tmp):
        mr, sr = _RowReader(master, m_names, batch_rows), _RowReader(slave, s_names, batch_rows)
        mr.skip(a)
        sr.skip(a + d)
        with pq.ParquetWriter(tmp, schema, write_page_checksum=True) as w:
            for lo in range(0, n, batch_rows):
                hi = min(n, lo + batch_rows)
                mb, sb = mr.take(hi - lo), sr.take(hi - lo)
                arr = np.full((hi - lo, len(columns)), np.nan)
                for j, (i, _) in enumerate(m_cols):
                    arr[:, i] = mb[:, j]
                for j, (i, _) in enumerate(s_cols):
                    arr[:, i] = sb[:, j]
                km = np.arange(lo + a, hi + a)  # master step of each row (the slave's is km + d)
                rx_m, off_m = mb[:, len(m_cols)], mb[:, len(m_cols) + 1]
                rx_s, off_s = sb[:, len(s_cols)], sb[:, len(s_cols) + 1]
                if ages == "steps":  # the sender's step seq happened at the receiver's step seq -/+ d
                    arr[:, c_t2] = ((km + d) - rx_m) * dt
                    arr[:, c_t1] = (km - rx_s) * dt
                elif ages == "offset":
                    arr[:, c_t2] += off_m
                    arr[:, c_t1] += off_s
                if delays is not None:
                    arr[:, c_dfw] = delays[0][km]
                    arr[:, c_dbw] = delays[1][km + d]
                w.write_table(pa.table([numeric_array(pa, arr[:, i]) for i in range(len(columns))], schema=schema))
            if n == 0:
                w.write_table(schema.empty_table())

    path = atomic_write(Path(out_path), write)
    return MergeSummary(path=path, rows=n, diverged=diverged, scenario=sc, controller=controller, columns=columns,
                        row_match=rm)


def read_for_analysis(path: str | Path, controller: str, batch_rows: int = BATCH_ROWS):
    """The controller's own columns of a merged trace file, as a Trace for metrics and the figure
    (they read the standard columns only): one array of rows x columns, filled batch by batch,
    without the live-only columns (EXTRA_COLUMNS)."""
    nf = NodeFile(path)
    cols = run_columns(controller, nf.scenario)
    arr = np.empty((nf.num_rows, len(cols)))
    i = 0
    for b in nf.batches(cols, batch_rows):
        arr[i:i + b.shape[0]] = b
        i += b.shape[0]
    return Trace(array=arr, scenario=nf.scenario, controller=nf.controller, diverged=nf.diverged, source=nf.source,
                 columns=cols, info=nf.info)


def finite_clock_offsets(nf: NodeFile) -> bool:
    """Whether a node trace recorded at least one clock-offset estimate."""
    return "clock_offset" in nf.columns and any(bool(np.any(np.isfinite(b[:, 0]))) for b in nf.batches(["clock_offset"]))


__all__ = ["BATCH_ROWS", "MATCHES", "MergeSummary", "NodeFile", "ParquetRows", "RowMatch", "merge_node_files",
           "read_for_analysis", "row_match", "finite_clock_offsets"]
