"""`passivelink live`: master node, impairment proxy and slave node as three processes, then one trace.

Processes. The three are ordinary `passivelink node|proxy` commands (what a user runs on a rig),
started with a fresh temporary key. On loopback the orchestrator binds the UDP sockets itself
(127.0.0.1, ephemeral ports) and hands them down as inherited file descriptors, so no port can be
taken between choosing and binding it. With `netns=True` (Linux, root) the master runs in one
network namespace and the slave and proxy in another, joined by a veth pair; both are removed
afterwards.

Start. Each child prints `ready ...` once set up (imports take a second or two) and then reads a
wall-clock start instant from its stdin; the orchestrator sends the same instant to all, so step 0
of both nodes happens at the same moment and row k of each node trace is time k dt.

Merge. Row k of the live trace takes the master's columns from master row k and the slave's from
slave row k (the same instant, up to scheduling jitter); the nodes log under the simulator's own
column names (engine/period.py), so analysis/metrics.py reads the result unchanged. T1/T2 are packet
ages (receiver clock at the step - send time in the packet: one machine, one monotonic clock);
delay_fwd/delay_bwd are the delays the proxy actually applied to packet k (receive to send, NaN if
lost or never sent). Live-only columns follow: watchdog/gain/ran/late/limited/peer_hold/rx_seq of
each node (suffix _m, _s).
"""

from __future__ import annotations

import os
import queue
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
import tomllib
from contextlib import ExitStack, contextmanager
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import tomli_w

from ..analysis.metrics import metrics
from ..core import layout as L
from ..core.io import stage_outputs, write_json, write_text
from ..scenario import config as cfg
from ..scenario.loader import to_toml
from ..trace.trace import Trace, read_trace
from .keys import write_key_file
from .merge import AGES, EXTRA_COLUMNS, _EXTRA_NODE, NodeFile, merge_node_files, read_for_analysis, run_columns, session_index
from .proxy import FATE_RELAYED, LOG_DIGEST_KEY, LOG_META_KEY, ProxyLogError, open_proxy_log
from .stream import STREAM_SUFFIX, stream_summary, stream_to_parquet

NETNS_ADDR = ("10.201.0.1", "10.201.0.2")  # master / slave end of the veth pair (/30)


class LiveError(RuntimeError):
    """A live run could not be carried out; the message says which process and why."""


@dataclass
class LiveOptions:
    proxy: bool = True  # relay through the impairment proxy (else the nodes talk directly)
    netns: bool = False  # master in one network namespace, slave + proxy in another (root)
    stalls: dict = field(default_factory=dict)  # side -> ["AT:DUR", ...] injected stalls
    outage: str | None = None  # proxy outage "AT:DUR"
    node_args: list = field(default_factory=list)  # extra `passivelink node` options for both nodes
    proxy_args: list = field(default_factory=list)  # extra `passivelink proxy` options
    ready_timeout_s: float = 90.0
    start_delay_s: float = 0.5  # between the last 'ready' and step 0
    python: str = sys.executable
    figure_format: str = "png"  # figure.<format>: png, svg, pdf (analysis/plots.FIGURE_FORMATS)
    figure_style: str | None = None  # a Matplotlib style name or file for the figure
    side_args: dict = field(default_factory=dict)  # side -> extra `passivelink node` options for that node only
    ages: str = "clock"  # how the merge computes T1/T2 (merge_traces): one host shares one clock


@dataclass
class LiveResult:
    metrics: dict
    timing: dict
    out: Path

    @property
    def trace(self):
        """The merged trace, read whole from DIR/trace.parquet (the run itself never holds it)."""
        return read_trace(self.out / "trace.parquet")


# --- merge ---------------------------------------------------------------------------------------
def merge_traces(master, slave, proxy_log: np.ndarray | None, sc: cfg.Scenario, controller: str, info: dict | None = None,
                 ages: str = "clock", proxy_sessions: list | None = None):
    """One live Trace from the two node traces and the proxy log.

    Node traces carry the trace's own columns (engine/period.py writes them under those names), so
    the merge takes each column from the side that owns it (core/layout.TRACE owner; the time from
    the master), the applied delays from the proxy log, and appends the nodes' bookkeeping
    (EXTRA_COLUMNS). ages="clock": T1/T2 = receiver time - send time in the packet (one machine:
    one monotonic clock). ages="steps": T = (k - newest accepted seq) dt, for nodes on two machines
    whose monotonic clocks are unrelated (valid when both started together, e.g. --start-at with NTP).
    ages="offset": the clock ages corrected by the receiver's clock-offset estimate on that row
    (live/session.py: T1 = t_s - send_t_m + (clock_m - clock_s)), for two machines; its error is
    within the row's clock_unc. proxy_sessions: the proxy's learned session ids (its report), so
    the delays come from the packets of the session the nodes used.
    """
    if ages not in AGES:
        raise ValueError(f"ages {ages!r}: expected one of {', '.join(AGES)}")
    columns = run_columns(controller, sc) + EXTRA_COLUMNS
    n = min(master.array.shape[0], slave.array.shape[0])
    arr = np.full((n, len(columns)), np.nan)

    def take(tr, name):
        return tr[name][:n] if name in tr.columns else np.full(n, np.nan)

    for i, name in enumerate(columns[:len(columns) - len(EXTRA_COLUMNS)]):
        owner = L.column_owner(name) if L.base_column(name) in L.TRACE else \
            ("master" if name in master.columns else "slave")
        arr[:, i] = take(slave if owner == "slave" else master, name)
    col = {c: i for i, c in enumerate(columns)}
    c_t1, c_t2 = col["T1"], col["T2"]
    if ages == "steps":
        dt = sc.simulation.dt_s
        arr[:, c_t2] = (np.arange(n) - take(master, "rx_seq")) * dt
        arr[:, c_t1] = (np.arange(n) - take(slave, "rx_seq")) * dt
    elif ages == "offset":
        arr[:, c_t2] += take(master, "clock_offset")
        arr[:, c_t1] += take(slave, "clock_offset")
    for name in _EXTRA_NODE:
        arr[:, col[name + "_m"]] = take(master, name)
        arr[:, col[name + "_s"]] = take(slave, name)
    if proxy_log is not None and proxy_log.size:
        session = session_index(proxy_sessions, master.info)
        arr[:, col["delay_fwd"]] = applied_delays(proxy_log, 0, n, session)
        arr[:, col["delay_bwd"]] = applied_delays(proxy_log, 1, n, session)
    diverged = bool(master.diverged or slave.diverged)
    return Trace(array=arr, scenario=sc, controller=controller, diverged=diverged, source="live",
                 columns=columns, info=info or {})


def applied_delays(log: np.ndarray, leg: int, n: int, session: int | None = None) -> np.ndarray:
    """Delay the proxy applied to packet k of a leg (send - receive), NaN if not relayed. With
    `session` (an index into the proxy's sessions), only that session's packets count: a replayed
    packet of another session is relayed by the proxy, rejected by the node, and not this run's."""
    out = np.full(n, np.nan)
    keep = (log[:, 0] == leg) & (log[:, 2] >= 0) & (log[:, 2] < n)
    if session is not None:
        keep &= log[:, 7] == session
    rows = log[keep]
    seq = rows[:, 2].astype(np.int64)
    _, first = np.unique(seq, return_index=True)  # a replayed seq: keep its first datagram
    rows, seq = rows[first], seq[first]
    ok = rows[:, 6] == FATE_RELAYED
    out[seq[ok]] = rows[ok, 5] - rows[ok, 3]
    return out


# --- processes -----------------------------------------------------------------------------------
def ip_command() -> str | None:
    return shutil.which("ip") or next((p for p in ("/usr/sbin/ip", "/sbin/ip", "/usr/bin/ip") if os.path.exists(p)), None)


def netns_unavailable() -> str | None:
    """None if two network namespaces can be made here, else the reason they cannot."""
    if not sys.platform.startswith("linux"):
        return "network namespaces need Linux"
    if os.geteuid() != 0:
        return "network namespaces need root"
    ip = ip_command()
    if ip is None:
        return "the 'ip' command (iproute2) is not installed"
    name = f"plprobe{os.getpid()}"
    r = subprocess.run([ip, "netns", "add", name], capture_output=True, text=True)
    if r.returncode != 0:
        return f"'ip netns add' failed: {r.stderr.strip() or r.returncode}"
    subprocess.run([ip, "netns", "del", name], capture_output=True)
    return None


@contextmanager
def netns_pair():
    """Two fresh namespaces joined by a veth pair; yields (master_ns, slave_ns). Always cleaned up."""
    reason = netns_unavailable()
    if reason:
        raise LiveError(f"--netns: {reason}")
    ip = ip_command()
    tag = f"{os.getpid()}"
    ns = (f"pl{tag}m", f"pl{tag}s")
    veth = (f"plm{tag}", f"pls{tag}")

    def run(*args):
        r = subprocess.run([ip, *args], capture_output=True, text=True)
        if r.returncode != 0:
            raise LiveError(f"--netns: 'ip {' '.join(args)}' failed: {r.stderr.strip()}")

    made = []
    try:
        for n in ns:
            run("netns", "add", n)
            made.append(n)
        run("link", "add", veth[0], "type", "veth", "peer", "name", veth[1])
        for n, v, a in zip(ns, veth, NETNS_ADDR):
            run("link", "set", v, "netns", n)
            run("-n", n, "addr", "add", f"{a}/30", "dev", v)
            run("-n", n, "link", "set", v, "up")
            run("-n", n, "link", "set", "lo", "up")
        yield ns
    finally:
        for n in made:  # deleting a namespace destroys its end of the veth, and so the pair
            subprocess.run([ip, "netns", "del", n], capture_output=True)


def _die_with_parent(parent_pid: int):
    """preexec_fn: the child gets SIGTERM when `live` dies, however it dies (kill -9 included), so it
    stops, writes what it recorded and exits (Linux prctl(PR_SET_PDEATHSIG); elsewhere nothing).
    The children run in their own session (no terminal signals), so this is their link to us."""
    if _LIBC is None:
        return None

    def preexec():
        _LIBC.prctl(1, int(signal.SIGTERM), 0, 0, 0)  # PR_SET_PDEATHSIG = 1
        if os.getppid() != parent_pid:  # the parent died before the prctl: nobody will signal us
            os._exit(1)

    return preexec


def _load_libc():
    if not sys.platform.startswith("linux"):
        return None
    try:
        import ctypes

        return ctypes.CDLL(None, use_errno=True)  # loaded here, not in the forked child (no dlopen there)
    except OSError:
        return None


_LIBC = _load_libc()


class _Child:
    """A child process whose stdout is read by a thread (no pipe can fill up and block it)."""

    def __init__(self, name, argv, log_path, pass_fds=()):
        self.name = name
        self.log_path = log_path
        self._err = open(log_path, "w")
        self.proc = subprocess.Popen(argv, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=self._err,
                                     pass_fds=tuple(pass_fds), text=True, start_new_session=True,
                                     preexec_fn=_die_with_parent(os.getpid()))
        self.lines: queue.Queue = queue.Queue()
        self.output: list[str] = []
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self):
        for line in self.proc.stdout:
            self.output.append(line.rstrip("\n"))
            self.lines.put(line)
        self.lines.put(None)

    def wait_ready(self, deadline):
        while True:
            try:
                line = self.lines.get(timeout=max(0.01, deadline - time.monotonic()))
            except queue.Empty:
                raise LiveError(f"{self.name} did not get ready in time; see {self.log_path}") from None
            if line is None:
                raise LiveError(f"{self.name} exited during start-up (exit {self.proc.wait()}): {self.stderr_tail()}")
            if line.startswith("ready"):
                return line

    def start(self, start_at):
        try:
            self.proc.stdin.write(f"{start_at!r}\n")
            self.proc.stdin.close()
        except (BrokenPipeError, OSError):
            pass

    def stderr_tail(self):
        self._err.flush()
        try:
            lines = [ln for ln in Path(self.log_path).read_text().splitlines() if ln.strip()]
        except OSError:
            return "(no log)"
        return lines[-1] if lines else "(no output)"

    def terminate(self):
        if self.proc.poll() is None:
            try:
                self.proc.send_signal(signal.SIGTERM)
            except ProcessLookupError:
                pass

    def close(self):
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait()
        self._err.close()


def _udp(host="127.0.0.1"):
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind((host, 0))
    return s


def _addr(s) -> str:
    h, p = s.getsockname()[:2]
    return f"{h}:{p}"


def write_scenario_file(sc: cfg.Scenario, path: Path) -> Path:
    """The resolved scenario as TOML, with relative input paths made absolute (the file moves)."""
    data = tomllib.loads(to_toml(sc))

    def fix(d):
        if isinstance(d, dict):
            for k, v in d.items():
                if k == "path" and isinstance(v, str):
                    d[k] = str(Path(v).resolve())
                else:
                    fix(v)
        elif isinstance(d, list):
            for v in d:
                fix(v)

    fix(data)
    return write_text(path, tomli_w.dumps(data))


def run_live(sc: cfg.Scenario, controller: str, out: Path, opts: LiveOptions | None = None) -> LiveResult:
    """Run master, (proxy,) slave live for the scenario's duration; merge; write DIR outputs.

    Ctrl-C or SIGTERM stops the nodes early; what they recorded is still merged and written.
    """
    opts = opts or LiveOptions()
    out = Path(out)
    with _sigterm_as_interrupt():
        return _run_live(sc, controller, out, opts)


_STOP_SIGNAL = [None]  # the signal that interrupted the current run_live ("SIGINT" / "SIGTERM")


@contextmanager
def _sigterm_as_interrupt():
    """SIGTERM to the orchestrator stops the run like Ctrl-C does: nodes stop, traces are merged
    (the command then exits 143 instead of 130)."""
    _STOP_SIGNAL[0] = None
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum, frame):
        _STOP_SIGNAL[0] = signal.Signals(signum).name
        raise KeyboardInterrupt

    old = signal.signal(signal.SIGTERM, handler)
    old_int = signal.signal(signal.SIGINT, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, old)
        signal.signal(signal.SIGINT, old_int)


def stop_children(children, timeout_s: float = 30.0) -> None:
    """SIGTERM to each child still running (nodes first, as given), then wait; SIGKILL what does not
    stop in timeout_s (its stream on disk is what survives). Ctrl-C meanwhile does not cut this short."""
    for c in children:
        c.terminate()
    deadline = time.monotonic() + timeout_s
    for c in children:
        while True:
            try:
                c.proc.wait(timeout=max(0.01, deadline - time.monotonic()))
                break
            except subprocess.TimeoutExpired:
                c.proc.kill()
            except KeyboardInterrupt:
                continue  # a second Ctrl-C: keep waiting for the traces to be written


def recover_trace(nodes_dir: Path, side: str):
    """The node's trace file, opened for reading in batches (live/merge.NodeFile): <side>.parquet
    if it wrote one, else what its row stream holds up to its last flush (a node that was killed),
    converted batch by batch to <side>.parquet with "recovered" in its info; None if neither exists."""
    path = nodes_dir / f"{side}.parquet"
    if path.exists():
        try:
            return NodeFile(path)
        except Exception:
            pass
    stream = nodes_dir / f"{side}{STREAM_SUFFIX}"
    if not stream.exists():
        return None
    try:
        meta, rows, complete = stream_summary(stream)
    except Exception:
        return None
    if "scenario_toml" not in meta:  # killed before its stream's first message was whole
        return None
    meta["info"] = {"recovered": {"from": stream.name, "rows": rows, "ended_in_a_cut_batch": not complete}}
    try:
        stream_to_parquet(stream, path, meta)
        return NodeFile(path)
    except Exception:
        return None


def _host_t0(info: dict) -> float:
    return info.get("t0_monotonic", 0.0) - info.get("clock_offset_injected_s", 0.0)


def _fault_message(faults, nodes_dir) -> str:
    if not faults:
        return f"a node wrote no trace; see the logs in {nodes_dir}"
    f = faults[0]
    code = f" (exit {f['exit']})" if f["exit"] is not None else ""
    return f"{f['process']} {f['what']}{code}: {f['log']}" if f["process"] != "live" else f"{f['what']}; see {f['log']}"


def _run_live(sc, controller, out, opts) -> LiveResult:
    # lazy: matplotlib (~0.5 s) is needed for the figure after the run; imported here, not at the
    # top, it does not delay the start of the three processes
    from ..analysis.plots import run_figure

    nodes_dir = out / "nodes"
    nodes_dir.mkdir(parents=True, exist_ok=True)
    for stale in ("master.parquet", "slave.parquet", "proxy.parquet", f"master{STREAM_SUFFIX}", f"slave{STREAM_SUFFIX}",
                  f"proxy{STREAM_SUFFIX}"):
        (nodes_dir / stale).unlink(missing_ok=True)
    scen = write_scenario_file(sc, nodes_dir / "scenario.toml")
    cli = [opts.python, "-m", "passivelink"]  # the `passivelink` command of this interpreter (__main__.py)
    with ExitStack() as stack:
        keydir = Path(stack.enter_context(tempfile.TemporaryDirectory(prefix="passivelink-key-")))
        key = write_key_file(keydir / "live.key")
        socks = []  # loopback mode: bound here, inherited by the children
        children: list[_Child] = []

        def cleanup():
            for c in children:
                c.close()
            for s in socks:
                s.close()

        stack.callback(cleanup)
        node_common = ["--controller", controller, "--key-file", str(key), "--start-at", "-", *map(str, opts.node_args)]
        if opts.netns:
            ns_m, ns_s = stack.enter_context(netns_pair())
            ip = ip_command()
            pre = {"master": [ip, "netns", "exec", ns_m], "slave": [ip, "netns", "exec", ns_s]}
            a_m, a_s = NETNS_ADDR
            m_listen, s_listen = f"{a_m}:47001", ("127.0.0.1:47002" if opts.proxy else f"{a_s}:47002")
            # The backward leg sends to the master over the veth: bound to 127.0.0.1 its datagrams
            # would carry a loopback source address, which the kernel does not route off-host.
            p_fwd, p_bwd = f"{a_s}:47010", "0.0.0.0:47011"
            m_args = ["--listen", m_listen, "--peer", p_fwd if opts.proxy else s_listen]
            s_args = ["--listen", s_listen, "--peer", "127.0.0.1:47011" if opts.proxy else m_listen]
            p_args = ["--listen", p_fwd, "--to", s_listen, "--back-listen", p_bwd, "--back-to", m_listen]
            fds = {"master": (), "slave": (), "proxy": ()}
            pre["proxy"] = pre["slave"]
        else:
            sm, ss_, pf, pb = _udp(), _udp(), _udp(), _udp()
            socks += [sm, ss_, pf, pb]
            pre = {"master": [], "slave": [], "proxy": []}
            m_args = ["--listen-fd", str(sm.fileno()), "--peer", _addr(pf if opts.proxy else ss_)]
            s_args = ["--listen-fd", str(ss_.fileno()), "--peer", _addr(pb if opts.proxy else sm)]
            p_args = ["--listen-fd", str(pf.fileno()), "--to", _addr(ss_),
                      "--back-listen-fd", str(pb.fileno()), "--back-to", _addr(sm)]
            fds = {"master": (sm.fileno(),), "slave": (ss_.fileno(),), "proxy": (pf.fileno(), pb.fileno())}
        specs = []
        for side, args in (("slave", s_args), ("master", m_args)):
            stall = [a for s in opts.stalls.get(side, []) for a in ("--inject-stall", s)]
            specs.append((side, pre[side] + cli + ["node", side, str(scen), *node_common, *args, *stall,
                                                   *map(str, opts.side_args.get(side, [])),
                                                   "--out", str(nodes_dir)], fds[side]))
        if opts.proxy:
            outage = ["--outage", opts.outage] if opts.outage else []
            # The proxy is stopped by SIGTERM once the nodes are done; its --duration only makes sure
            # it cannot outlive an orchestrator that was killed.
            guard = f"{sc.simulation.duration_s + opts.start_delay_s + 120.0:g}"
            specs.insert(1, ("proxy", pre["proxy"] + cli + ["proxy", "--scenario", str(scen), "--key-file", str(key), *p_args, *outage,
                                                            "--duration", guard, "--start-at", "-",
                                                            *map(str, opts.proxy_args),
                                                            "--log", str(nodes_dir / "proxy.parquet")],
                             fds["proxy"]))
        for name, argv, pass_fds in specs:
            children.append(_Child(name, argv, nodes_dir / f"{name}.log", pass_fds))
        for s in socks:  # the children hold their own copies now
            s.close()
        socks.clear()
        deadline = time.monotonic() + opts.ready_timeout_s
        for c in children:
            c.wait_ready(deadline)
        start_at = time.time() + opts.start_delay_s
        for c in children:
            c.start(start_at)
        nodes = [c for c in children if c.name != "proxy"]
        interrupted = None
        faults = []
        t_started = time.monotonic()

        def fault(c, what):
            faults.append({"process": c.name, "exit": c.proc.returncode, "what": what,
                           "at_s": round(time.monotonic() - t_started, 3), "log": c.stderr_tail()})

        try:
            limit = time.monotonic() + opts.start_delay_s + sc.simulation.duration_s + 60.0
            while any(c.proc.poll() is None for c in nodes):
                failed = [c for c in children if c.proc.poll() not in (None, 0)]
                if failed:  # one process died: stop the others, keep what everyone recorded
                    for c in failed:
                        fault(c, "died")
                    break
                if time.monotonic() > limit:
                    faults.append({"process": "live", "exit": None, "what": "the nodes did not finish in time",
                                   "at_s": round(time.monotonic() - t_started, 3), "log": str(nodes_dir)})
                    break
                time.sleep(0.05)
        except KeyboardInterrupt:
            interrupted = _STOP_SIGNAL[0] or "SIGINT"  # stop everyone cleanly and keep what was recorded
        stop_children(nodes + [c for c in children if c.name == "proxy"])
        for c in children:
            # 143/130: stopped by the signal sent above (or by the parent-death signal)
            if c.proc.returncode not in (0, 130, 143) and not any(f["process"] == c.name for f in faults):
                fault(c, "failed")
        outputs = {c.name: c.output for c in children}
    write_json(nodes_dir / "output.json", outputs, indent=1)
    master = recover_trace(nodes_dir, "master")
    slave = recover_trace(nodes_dir, "slave")
    plog, proxy_rep, sessions, proxy_error = None, None, None, None
    if opts.proxy and not (nodes_dir / "proxy.parquet").exists() and (nodes_dir / f"proxy{STREAM_SUFFIX}").exists():
        try:  # a killed proxy: its log to the last flush
            stream = nodes_dir / f"proxy{STREAM_SUFFIX}"
            pmeta, rows, complete = stream_summary(stream)
            pmeta["recovered"] = {"from": stream.name, "rows": rows, "ended_in_a_cut_batch": not complete}
            stream_to_parquet(stream, nodes_dir / "proxy.parquet", pmeta, key=LOG_META_KEY, digest_key=LOG_DIGEST_KEY)
        except Exception as exc:
            proxy_error = f"recovering the proxy's log stream failed ({type(exc).__name__})"
    if opts.proxy and (nodes_dir / "proxy.parquet").exists():
        try:
            plog, pmeta = open_proxy_log(nodes_dir / "proxy.parquet")
            proxy_rep = pmeta.get("report")
            sessions = (proxy_rep or {}).get("sessions")
        except ProxyLogError as exc:  # merged without the applied delays, the reason recorded
            proxy_error = str(exc)
    timing = {
        "master": master.info if master else None, "slave": slave.info if slave else None, "proxy": proxy_rep,
        # on this host's one clock: each node reports t0 on its own (possibly shifted) clock
        "start_skew_s": (abs(_host_t0(master.info) - _host_t0(slave.info)) if master and slave else None),
        "mode": ("netns" if opts.netns else "loopback") + ("+proxy" if opts.proxy else ""),
        "interrupted": interrupted is not None,
        "signal": interrupted,
        "faults": faults,
        "ages": opts.ages,
        **({"proxy_log_error": proxy_error} if proxy_error else {}),
    }
    if master is None or slave is None:
        write_json(out / "timing.json", timing)
        missing = [side for side, tr in (("master", master), ("slave", slave)) if tr is None]
        raise LiveError(_fault_message(faults, nodes_dir) + f"; no trace from {', '.join(missing)}: nothing to merge "
                        f"(kept {out / 'timing.json'})")
    # Merged from the node files batch by batch (live/merge.py); metrics and the figure read the
    # controller's columns of the merged file. Staged, then moved into DIR (core/io.stage_outputs:
    # DIR exists, with nodes/, so each file is renamed and DIR's completion marker written last).
    with stage_outputs(out) as tmp:
        merged = merge_node_files(master, slave, tmp / "trace.parquet", plog, info={"live": timing}, ages=opts.ages,
                                  proxy_sessions=sessions, sc=sc, controller=controller)
        tr = read_for_analysis(tmp / "trace.parquet", controller)
        m = metrics(tr)
        write_json(tmp / "metrics.json", m)
        write_json(tmp / "timing.json", timing)
        run_figure(tr, tmp / f"figure.{opts.figure_format}", title=f"{sc.name} - {controller} (live)",
                   style=opts.figure_style)
        del tr
    if faults:
        raise LiveError(_fault_message(faults, nodes_dir) + f"; kept and merged what was recorded ({merged.rows} "
                        f"rows) in {out}")
    return LiveResult(metrics=m, timing=timing, out=out)
