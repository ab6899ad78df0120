"""`passivelink node`, `proxy`, `live`, `keygen` (issue 5).

Imported at every start-up (cli/main.py registers these commands), so the live/ modules are
imported inside the commands: even the stdlib-only ones (net: socket, keys: hashlib/OpenSSL,
safety) would add ~10 ms to `passivelink --help`, the others load pydantic and Numba.
"""

from __future__ import annotations

import json
import math
import sys
import threading
import time
import warnings
from contextlib import contextmanager
from pathlib import Path
from typing import List, Optional

import typer

from .common import (CONTROLLER_HELP, SET_HELP, SET_METAVAR, CliError, RegistryHelpCommand, console, err_console,
                     metrics_table, status_line, warn_lines, write_json)
from .figure_opts import check_figure_options, format_option, style_option

node_app = typer.Typer(no_args_is_help=True, rich_markup_mode=None,
                       help="Run one half of an architecture in real time against a device, over UDP.")

START_HELP = ("When step 0 happens: a Unix time (both nodes given the same one start together), "
              "'-' to read it from stdin after printing 'ready', or 'now' (default).")
KEY_HELP = "Shared HMAC key file (make one with 'passivelink keygen'); both nodes need the same."


def _scenario(scenario: str | None, set_: list[str] | None, duration: float | None):
    from ..scenario.loader import apply_override, load_raw, validate  # lazy: pydantic

    data = load_raw(scenario or None, set_)
    if duration is not None:
        if not (duration > 0 and math.isfinite(duration)):
            raise CliError(f"--duration {duration!r}: must be a positive number of seconds")
        apply_override(data, "simulation.duration_s", float(duration))
    return validate(data)


def _limits(sc, force_limit, velocity_limit, force_norm_limit, velocity_norm_limit):
    """The node's safety limits: the scenario's live.safety section, each option given replacing its
    value (one value for every axis); a bad one is a one-line error."""
    from ..live.safety import Limits, LimitsError  # lazy (see the module docstring)

    lim = Limits.from_scenario(sc, force_limit, velocity_limit, force_norm_limit, velocity_norm_limit)
    try:
        lim.axes(sc.simulation.dof)
    except LimitsError as exc:
        raise CliError(str(exc)) from None
    return lim


def _addr(text: str | None, what: str):
    from ..live.net import parse_addr  # lazy: socket (see the module docstring)

    if text is None:
        return None
    try:
        return parse_addr(text)
    except ValueError as exc:
        raise CliError(f"{what}: {exc}") from None


START_AHEAD_MAX_S = 86400.0  # a rendezvous more than a day ahead is a typo, not a plan


def _start_at(text: str, stdin: bool = True) -> float | None:
    """Parse --start-at; '-' reads the instant from stdin (the 'ready' line has been printed).

    With stdin=False, '-' is returned unparsed as None (a check before any socket is opened)."""
    import time

    if text == "now":
        return None
    if text == "-":
        if not stdin:
            return None
        line = sys.stdin.readline().strip()
        text = line or "now"
        if text == "now":
            return None
    try:
        t = float(text)
    except ValueError:
        raise CliError(f"--start-at {text!r}: expected a Unix time, '-' or 'now'") from None
    # inf/nan would wait forever; so would an instant years ahead (the wait only ends on a signal)
    if not (math.isfinite(t) and t <= time.time() + START_AHEAD_MAX_S):
        raise CliError(f"--start-at {text!r}: expected a finite Unix time at most {START_AHEAD_MAX_S:g} s from now, "
                       "'-' or 'now'")
    return t


RT_PRIORITY_MAX = 99  # SCHED_FIFO priorities on Linux are 1..99


def _check_number(what: str, v: float | None, low: float = 0.0, strict: bool = False, inf_ok: bool = False,
                  unit: str = "") -> None:
    """Refuse a numeric option outside [low, inf) (or (low, inf) if strict), NaN, and infinity
    unless inf_ok; the one-line error names the option and what is allowed. None passes (default)."""
    if v is None:
        return
    ok = (v > low if strict else v >= low) and (math.isfinite(v) or (inf_ok and v > 0))
    if not ok:
        rel = ">" if strict else ">="
        kind = "a number" if inf_ok else "a finite number"
        extra = " (inf for none)" if inf_ok else ""
        raise CliError(f"{what} {v!r}: must be {kind} {rel} {low:g}{unit}{extra}")


def _check_int(what: str, v: int | None, low: int, high: int | None = None) -> None:
    """Refuse an integer option outside low..high (None passes: the option was not given)."""
    if v is None:
        return
    if v < low or (high is not None and v > high):
        allowed = f"{low}..{high}" if high is not None else f">= {low}"
        raise CliError(f"{what} {v}: must be an integer {allowed}")


def _check_node_numbers(duration: float | None, watchdog: float, ramp: float, spin: float, force_limit: float | None,
                        velocity_limit: float | None, rt_priority: int, rt_max: int = RT_PRIORITY_MAX,
                        hold_stiffness: float | None = None, hold_damping: float | None = None,
                        force_norm_limit: float | None = None, velocity_norm_limit: float | None = None) -> None:
    """The numeric options a node takes (`node` and `live` pass them on), checked before anything runs."""
    _check_number("--duration", duration, strict=True, unit=" [s]")
    _check_number("--watchdog", watchdog, unit=" [s]")
    _check_number("--ramp", ramp, unit=" [s]")
    _check_number("--spin", spin, unit=" [s]")
    _check_number("--force-limit", force_limit, strict=True, inf_ok=True, unit=" [N]")
    _check_number("--velocity-limit", velocity_limit, strict=True, inf_ok=True, unit=" [m/s]")
    _check_number("--force-norm-limit", force_norm_limit, strict=True, inf_ok=True, unit=" [N]")
    _check_number("--velocity-norm-limit", velocity_norm_limit, strict=True, inf_ok=True, unit=" [m/s]")
    _check_int("--rt-priority", rt_priority, 0, rt_max)
    # the hold is a passive spring-damper only with both >= 0 (safety.py)
    _check_number("--hold-stiffness", hold_stiffness, unit=" [N/m]")
    _check_number("--hold-damping", hold_damping, unit=" [N s/m]")


def _read_key(key_file):
    """The shared key of --key-file (one-line error if unreadable), warning if others can read it."""
    from ..live.keys import KeyFileError, key_file_is_private, read_key_file  # lazy: hashlib/OpenSSL

    try:
        key = read_key_file(key_file)
    except KeyFileError as exc:
        raise CliError(str(exc)) from None
    if not key_file_is_private(key_file):
        err_console.print(f"warning: key file {str(key_file)!r} is readable by others (chmod 600 it)", highlight=False)
    return key


CHECK_STEPS = 16  # periods of the scenario prepare() is tried on before a live run (see _check_controller)


def _check_controller(sc, controller: str):
    """Unknown controller, unreadable CSV (reference, delay trace), r-passivity warnings: a clean
    error before any socket opens. prepare() is tried on the scenario cut to CHECK_STEPS periods:
    what it checks does not depend on the duration, and its per-period arrays for an hour-long
    run would stay in the node's memory (the allocator keeps freed heap)."""
    from ..engine.prepare import prepare  # lazy: Numba

    short = sc.model_copy(update={"simulation": sc.simulation.model_copy(
        update={"duration_s": min(sc.simulation.duration_s, CHECK_STEPS * sc.simulation.dt_s)})})
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        prepare(short, controller)
    warn_lines(caught)


def _device_args(items: list[str] | None) -> dict:
    from ..scenario.loader import parse_value  # lazy: pydantic

    out = {}
    for item in items or []:
        k, sep, v = item.partition("=")
        if not sep or not k.strip():
            raise CliError(f"--device-arg {item!r}: expected key=value")
        out[k.strip()] = parse_value(v.strip())
    return out


def _run_node(side: str, scenario, controller, set_, duration, listen, listen_fd, peer, key_file, out, start_at,
              watchdog, ramp, hold_stiffness, hold_damping, force_limit, velocity_limit, spin, device, device_arg,
              inject_stall, rt_priority, as_json, view_to=None, inject_clock_offset=0.0, dry_run=False,
              force_norm_limit=None, velocity_norm_limit=None):
    # Numbers first: a bad one is refused in milliseconds, before Numba loads or a socket opens.
    _check_node_numbers(duration, watchdog, ramp, spin, force_limit, velocity_limit, rt_priority,
                        hold_stiffness=hold_stiffness, hold_damping=hold_damping,
                        force_norm_limit=force_norm_limit, velocity_norm_limit=velocity_norm_limit)
    _check_int("--listen-fd", listen_fd, 0)
    if not (math.isfinite(inject_clock_offset) and abs(inject_clock_offset) <= 1e6):
        raise CliError(f"--inject-clock-offset {inject_clock_offset!r}: must be a finite number of seconds, |x| <= 1e6")
    _start_at(start_at, stdin=False)
    # lazy: device and node load Numba, keys (in _read_key) hashlib, net socket (see the module docstring)
    from ..live.device import DeviceSpecError
    from ..live.net import parse_window
    from ..live.node import Node, NodeConfig, format_report

    sc = _scenario(scenario, set_, duration)
    name = controller or sc.controller
    _check_controller(sc, name)
    limits = _limits(sc, force_limit, velocity_limit, force_norm_limit, velocity_norm_limit)
    if view_to is not None and sc.simulation.dof > 1:
        raise CliError(f"--view-to: the live view shows 1-DOF runs only so far (simulation.dof = {sc.simulation.dof})")
    if dry_run:
        return _dry_run(side, sc, name, out, device, device_arg, watchdog, ramp, hold_stiffness, hold_damping,
                        limits, as_json)
    if peer is None or key_file is None:
        raise CliError(f"{'--peer' if peer is None else '--key-file'} is required (unless --dry-run)")
    if (listen is None) == (listen_fd is None):
        raise CliError("give exactly one of --listen HOST:PORT or --listen-fd FD")
    key = _read_key(key_file)
    try:
        stalls = tuple(parse_window(s) for s in inject_stall or [])
    except ValueError as exc:
        raise CliError(f"--inject-stall: {exc}") from None
    cfg = NodeConfig(side=side, scenario=sc, controller=name, key=key, peer=_addr(peer, "--peer"),
                     listen=_addr(listen, "--listen"), listen_fd=listen_fd, out=out, spin_s=spin,
                     watchdog_s=watchdog, ramp_s=ramp, hold_stiffness_N_per_m=hold_stiffness,
                     hold_damping_Ns_per_m=hold_damping, limits=limits,
                     stalls=stalls, device=device, device_args=_device_args(device_arg), rt_priority=rt_priority,
                     view_to=_addr(view_to, "--view-to"), clock_offset_s=inject_clock_offset)
    try:
        node = Node(cfg)
    except DeviceSpecError as exc:
        raise CliError(str(exc)) from None
    except OSError as exc:
        raise CliError(f"{side} node: cannot open its socket ({exc.strerror or exc})") from None
    host, port = node.address()[:2]
    # Before 'ready': from then on `live` may stop the node (SIGTERM) at any moment, also while it
    # waits for its start instant, and a stop must end the run cleanly (trace saved), not kill it.
    node.install_signal_handlers()
    print(f"ready {json.dumps({'side': side, 'listen': f'{host}:{port}', 'steps': node.n_steps})}", flush=True)
    t_start = _start_at(start_at)
    rep = node.run(t_start)
    paths = node.save(rep)
    if as_json:
        print(json.dumps(rep, indent=2))
    else:
        print(format_report(rep))
        print(f"wrote {paths[0]}, {paths[1]}")
    if rep["stopped_by"] == "peer-mismatch":
        raise CliError(f"{side} node: {rep['peer_error']}")
    if rep["stopped_by"] == "device-error":
        err_console.print(f"error: {side} device failed at step {rep['timing']['steps']}: {rep['device_error']} "
                          f"(device closed; the trace up to there is saved)", highlight=False, markup=False)
        raise typer.Exit(1)

    _exit_for_signal(rep["stopped_by"])


def _exit_for_signal(stopped_by) -> None:
    """After a stop by SIGINT / SIGTERM (what was recorded is written): exit 130 / 143."""
    code = {"SIGINT": 130, "SIGTERM": 143}.get(stopped_by)
    if code is not None:
        raise SystemExit(code)


def _dry_run(side, sc, name, out, device, device_arg, watchdog, ramp, hold_stiffness, hold_damping, limits, as_json):
    from ..live.device import DeviceSpecError  # lazy: Numba
    from ..live.dryrun import check_driver_config, dry_run, format_dry_run

    try:
        check_driver_config(sc, side, device, _device_args(device_arg))  # bad options: one line, nothing run
    except DeviceSpecError as exc:
        raise CliError(str(exc)) from None
    status_line(f"dry run: the {side} node of {name} on {sc.name} in lockstep against simulated plants")
    try:
        rep = dry_run(sc, name, side, out, device=device, device_args=_device_args(device_arg), watchdog_s=watchdog,
                      ramp_s=ramp, hold_stiffness_N_per_m=hold_stiffness, hold_damping_Ns_per_m=hold_damping,
                      limits=limits)
    except DeviceSpecError as exc:
        raise CliError(str(exc)) from None
    if as_json:
        print(json.dumps(rep, indent=2, default=float))
    else:
        print(format_dry_run(rep))
        print(f"wrote {out / f'{side}.parquet'}, {out / f'{side}-timing.json'}")


def _node_command(side: str):
    def command(
        scenario: str = typer.Argument(..., help="Built-in scenario name or TOML file (the same on both nodes)."),
        controller: Optional[str] = typer.Option(None, "--controller", "-c", metavar="NAME", help=CONTROLLER_HELP),
        set_: Optional[List[str]] = typer.Option(None, "--set", metavar=SET_METAVAR, help=SET_HELP),
        duration: Optional[float] = typer.Option(None, "--duration", help="Run time [s] (default: the scenario's duration)."),
        listen: Optional[str] = typer.Option(None, "--listen", help="Bind the UDP socket to HOST:PORT."),
        listen_fd: Optional[int] = typer.Option(None, "--listen-fd", help="Use an inherited, bound UDP socket (passivelink live)."),
        peer: Optional[str] = typer.Option(None, "--peer", help="HOST:PORT the packets go to (the other node or the proxy); required unless --dry-run."),
        key_file: Optional[Path] = typer.Option(None, "--key-file", help=KEY_HELP + " Required unless --dry-run."),
        out: Path = typer.Option(Path("out/live-node"), "--out", help=f"Folder for {side}.parquet and {side}-timing.json."),
        start_at: str = typer.Option("now", "--start-at", help=START_HELP),
        watchdog: float = typer.Option(0.25, "--watchdog", help="Trip when no valid packet arrived for this long [s]."),
        ramp: float = typer.Option(0.1, "--ramp", help="Watchdog force ramp to the safe command and back [s]."),
        hold_stiffness: Optional[float] = typer.Option(None, "--hold-stiffness", help="Slave hold stiffness [N/m] (default: scenario coupling stiffness)."),
        hold_damping: Optional[float] = typer.Option(None, "--hold-damping", help="Slave hold damping [N s/m] (default: critical for the hold spring, 2 sqrt(K m))."),
        force_limit: Optional[float] = typer.Option(None, "--force-limit", help="Actuator force limit [N] of every axis, on top of the devices' (default: the scenario's live.safety.force_limit_N, 50 N)."),
        velocity_limit: Optional[float] = typer.Option(None, "--velocity-limit", help="Brake while an axis's measured speed exceeds this [m/s] (default: live.safety.velocity_limit_m_per_s, 2 m/s)."),
        force_norm_limit: Optional[float] = typer.Option(None, "--force-norm-limit", help="Scale the force vector to this norm [N] when it is larger, keeping its direction (default: live.safety.force_norm_limit_N, none)."),
        velocity_norm_limit: Optional[float] = typer.Option(None, "--velocity-norm-limit", help="Brake while the speed |v| exceeds this [m/s] (default: live.safety.velocity_norm_limit_m_per_s, none)."),
        spin: float = typer.Option(0.0005, "--spin", help="Spin-wait this long before each deadline [s]."),
        device: str = typer.Option("sim", "--device", help="'sim' (the scenario's devices.<side>, by default the simulated device), a registered driver (passivelink device list) or package.module:factory."),
        device_arg: Optional[List[str]] = typer.Option(None, "--device-arg", metavar="KEY=VALUE", help="key=value passed to a plug-in device factory (repeatable)."),
        inject_stall: Optional[List[str]] = typer.Option(None, "--inject-stall", metavar="AT_S:DURATION_S", help="Block the loop at AT_S for DURATION_S (testing), e.g. 1.0:0.05."),
        rt_priority: int = typer.Option(0, "--rt-priority", help="Ask for SCHED_FIFO at this priority (0: normal scheduling)."),
        as_json: bool = typer.Option(False, "--json", help="Print the timing report as JSON."),
        view_to: Optional[str] = typer.Option(None, "--view-to", metavar="HOST:PORT",
                                              help="Send decimated rows to a live view (passivelink live --view)."),
        inject_clock_offset: float = typer.Option(0.0, "--inject-clock-offset", metavar="SECONDS", help="Shift this node's clock by SECONDS (testing: a second machine's clock)."),
        dry_run: bool = typer.Option(False, "--dry-run", help="No sockets, no hardware: run this node and its peer in lockstep against the simulated plants (the driver's options are validated, not opened) and compare with the simulator."),
    ):
        _run_node(side, scenario, controller, set_, duration, listen, listen_fd, peer, key_file, out, start_at,
                  watchdog, ramp, hold_stiffness, hold_damping, force_limit, velocity_limit, spin, device,
                  device_arg, inject_stall, rt_priority, as_json, view_to, inject_clock_offset, dry_run,
                  force_norm_limit, velocity_norm_limit)

    command.__doc__ = (f"Run the {side} half in real time (at the scenario's rate) against the {side} device; "
                       f"writes {side}.parquet and {side}-timing.json.")
    return command


node_app.command("master", cls=RegistryHelpCommand)(_node_command("master"))
node_app.command("slave", cls=RegistryHelpCommand)(_node_command("slave"))


def register(app: typer.Typer) -> None:
    """Add `node master|slave`, `proxy`, `keygen`, `live` and `live-merge` to the CLI (cli/main.py)."""
    app.add_typer(node_app, name="node")
    app.command()(proxy)
    app.command()(keygen)
    app.command(cls=RegistryHelpCommand)(live)
    app.command("live-merge")(live_merge)


def proxy(
    listen: Optional[str] = typer.Option(None, "--listen", help="Receive on HOST:PORT (first leg)."),
    listen_fd: Optional[int] = typer.Option(None, "--listen-fd", help="Use an inherited, bound UDP socket for the first leg."),
    to: str = typer.Option(..., "--to", help="Relay the first leg to HOST:PORT."),
    key_file: Path = typer.Option(..., "--key-file", help="The nodes' shared key file: the proxy authenticates every datagram and relays only the nodes' packets."),
    back_listen: Optional[str] = typer.Option(None, "--back-listen", help="Bidirectional: receive the backward leg on HOST:PORT."),
    back_listen_fd: Optional[int] = typer.Option(None, "--back-listen-fd", help="Inherited socket for the backward leg."),
    back_to: Optional[str] = typer.Option(None, "--back-to", help="Bidirectional: relay the backward leg to HOST:PORT."),
    scenario: Optional[str] = typer.Option(None, "--scenario", help="Take channel models and seed from this scenario (default: an ideal channel)."),
    set_: Optional[List[str]] = typer.Option(None, "--set", metavar=SET_METAVAR, help=SET_HELP + " E.g. channel.forward.loss={kind=\"bernoulli\",probability=0.05}."),
    direction: str = typer.Option("forward", "--direction", help="Channel model of the first leg: forward or backward (the backward leg is always backward)."),
    seed: Optional[int] = typer.Option(None, "--seed", help="Seed (default: the scenario's)."),
    outage: Optional[str] = typer.Option(None, "--outage", help="Drop everything during AT_S:DURATION_S after the start."),
    duration: Optional[float] = typer.Option(None, "--duration", help="Stop after this long [s] (default: until SIGINT/SIGTERM)."),
    start_at: str = typer.Option("now", "--start-at", help="Clock origin (for --outage and the log): " + START_HELP),
    log: Optional[Path] = typer.Option(None, "--log", help="Write the per-datagram log (Parquet) here when stopping."),
    # the default is live/proxy.LOG_ROWS_DEFAULT, spelled out: importing proxy here loads numpy (tested equal)
    log_rows: int = typer.Option(1_000_000, "--log-rows", help="Keep the newest N log rows per leg in memory (64 B each; older rows are counted, not kept). The --log file gets every row (streamed as they settle)."),
    rt_priority: int = typer.Option(0, "--rt-priority", help="Ask for SCHED_FIFO at this priority (0: normal scheduling)."),
    as_json: bool = typer.Option(False, "--json", help="Print the report as JSON."),
):
    """User-space UDP impairment relay applying the simulator's channel models (seeded, logged)."""
    # --seed: numpy seeds with integers >= 0; --duration nan/inf and --start-at inf would never stop
    _check_int("--listen-fd", listen_fd, 0)
    _check_int("--back-listen-fd", back_listen_fd, 0)
    _check_int("--seed", seed, 0)
    _check_int("--log-rows", log_rows, 1)
    _check_number("--duration", duration, strict=True, unit=" [s]")
    _check_int("--rt-priority", rt_priority, 0, RT_PRIORITY_MAX)
    _start_at(start_at, stdin=False)
    from ..live.net import open_socket, parse_window, resolve  # lazy: socket
    from ..live.proxy import Proxy, make_leg  # lazy: pydantic (channel models)

    if direction not in ("forward", "backward"):
        raise CliError(f"--direction {direction!r}: allowed: forward, backward")
    if (listen is None) == (listen_fd is None):
        raise CliError("give exactly one of --listen HOST:PORT or --listen-fd FD")
    two_way = back_to is not None or back_listen is not None or back_listen_fd is not None
    if two_way and (back_to is None or (back_listen is None) == (back_listen_fd is None)):
        raise CliError("a backward leg needs --back-to and exactly one of --back-listen / --back-listen-fd")
    if two_way and direction != "forward":
        raise CliError("--direction backward is for a one-way proxy; a bidirectional proxy's first leg is forward")
    try:
        out_outage = parse_window(outage) if outage else None
    except ValueError as exc:
        raise CliError(f"--outage: {exc}") from None
    key = _read_key(key_file)
    sc = _scenario(scenario, set_, None)
    try:
        sock = open_socket(_addr(listen, "--listen"), listen_fd)
        legs = [make_leg(direction, direction, sock, resolve(_addr(to, "--to")), sc, key, seed, log_rows)]
        if two_way:
            bsock = open_socket(_addr(back_listen, "--back-listen"), back_listen_fd)
            legs.append(make_leg("backward", "backward", bsock, resolve(_addr(back_to, "--back-to")), sc, key, seed, log_rows))
    except OSError as exc:
        raise CliError(f"proxy: cannot open a socket ({exc.strerror or exc})") from None
    # the log streams to LOG's name with .arrows as it settles, and becomes LOG when the proxy stops
    px = Proxy(legs, outage=out_outage, duration_s=duration, stream_path=log.with_suffix(".arrows") if log else None)
    listening = [f"{h}:{p}" for h, p in (leg.sock.getsockname()[:2] for leg in legs)]
    px.install_signal_handlers()  # before 'ready', as the node does
    print(f"ready {json.dumps({'proxy': listening})}", flush=True)
    t_start = _start_at(start_at)
    rep = px.run(t_start, rt_priority)
    if log is not None:
        px.save(log, rep)
    if as_json:
        print(json.dumps(rep, indent=2))
    else:
        for name, r in rep["legs"].items():
            late = r["release_late_s"]
            p99 = "-" if late["p99"] is None else f"{late['p99'] * 1e6:.0f} us"
            rejected = ", ".join(f"{k} {v}" for k, v in r["rejected"].items())
            print(f"proxy {name}: {r['received']} received; {r['datagrams']} packets, relayed {r['relayed']}, "
                  f"lost {r['lost']}, too late {r['too_late']}, outage {r['outage']}, pending {r['pending']}; "
                  f"release late p99 {p99}; rejected: {rejected}")
        if log is not None:
            print(f"wrote {log}")
    _exit_for_signal(rep["stopped_by"])


def keygen(
    out: Optional[Path] = typer.Option(None, "--out", help="Write the key here (mode 0600); default: print it."),
    force: bool = typer.Option(False, "--force", help="Replace an existing key file."),
):
    """Make a shared HMAC-SHA256 key for the live nodes (32 random bytes, hex)."""
    from ..live.keys import KeyFileError, generate_key, write_key_file  # lazy: hashlib/OpenSSL

    if out is None:
        print(generate_key().hex())
        return
    try:
        write_key_file(out, overwrite=force)
    except KeyFileError as exc:
        raise CliError(str(exc)) from None
    console.print(f"wrote {out} (copy it to the other machine over a trusted channel)", highlight=False)


def live(
    scenario: str = typer.Argument(..., help="Built-in scenario name or path to a TOML file."),
    controller: Optional[str] = typer.Option(None, "--controller", "-c", metavar="NAME", help=CONTROLLER_HELP),
    duration: Optional[float] = typer.Option(None, "--duration", help="Run time [s] (default: the scenario's duration)."),
    set_: Optional[List[str]] = typer.Option(None, "--set", metavar=SET_METAVAR, help=SET_HELP),
    out: Optional[Path] = typer.Option(None, "--out", help="Output folder (default out/<scenario>/<controller>-live)."),
    as_json: bool = typer.Option(False, "--json", help="Print the metrics as JSON."),
    use_proxy: bool = typer.Option(True, "--proxy/--no-proxy", help="Relay through the impairment proxy (scenario channel), or connect the nodes directly."),
    netns: bool = typer.Option(False, "--netns", help="Master in one network namespace, slave and proxy in another, joined by a veth pair (Linux, root)."),
    inject_stall: Optional[List[str]] = typer.Option(None, "--inject-stall", metavar="SIDE:AT_S:DURATION_S", help="SIDE:AT_S:DURATION_S, e.g. slave:1.0:0.05 (testing; repeatable)."),
    outage: Optional[str] = typer.Option(None, "--outage", help="Cut the proxy during AT_S:DURATION_S (watchdog test)."),
    watchdog: float = typer.Option(0.25, "--watchdog", help="Node watchdog timeout [s]."),
    ramp: float = typer.Option(0.1, "--ramp", help="Watchdog force ramp [s]."),
    force_limit: Optional[float] = typer.Option(None, "--force-limit", help="Node actuator force limit [N] of every axis (default: the scenario's live.safety, 50 N)."),
    velocity_limit: Optional[float] = typer.Option(None, "--velocity-limit", help="Node velocity limit [m/s] of every axis (default: live.safety, 2 m/s)."),
    force_norm_limit: Optional[float] = typer.Option(None, "--force-norm-limit", help="Node force norm limit [N] (default: live.safety, none)."),
    velocity_norm_limit: Optional[float] = typer.Option(None, "--velocity-norm-limit", help="Node speed limit |v| [m/s] (default: live.safety, none)."),
    spin: float = typer.Option(0.0005, "--spin", help="Spin-wait before each deadline [s]."),
    rt_priority: int = typer.Option(0, "--rt-priority", help="SCHED_FIFO priority for the nodes and the proxy (0: normal scheduling; needs root or CAP_SYS_NICE)."),
    compare_sim: bool = typer.Option(False, "--compare-sim", help="Also simulate the same scenario and show both."),
    view: bool = typer.Option(False, "--view", help="Serve the running session to Foxglove / Lichtblick over WebSocket "
                                                    "(ws://127.0.0.1:8765; extra passivelink[view]); docs/live.md."),
    view_port: int = typer.Option(8765, "--view-port", metavar="PORT", help="The live view's port (0: any free one)."),
    fmt: str = format_option(),
    style: Optional[str] = style_option(),
):
    """Run master, proxy and slave live as three processes on loopback; write trace, metrics, timing, figure."""
    # the proxy runs at rt_priority + 1 (below), so the nodes' maximum is one less
    _check_node_numbers(duration, watchdog, ramp, spin, force_limit, velocity_limit, rt_priority,
                        rt_max=RT_PRIORITY_MAX - 1, force_norm_limit=force_norm_limit,
                        velocity_norm_limit=velocity_norm_limit)
    sc = _scenario(scenario, set_, duration)
    name = controller or sc.controller
    _check_controller(sc, name)
    _limits(sc, force_limit, velocity_limit, force_norm_limit, velocity_norm_limit)
    if view and sc.simulation.dof > 1:
        raise CliError(f"--view: the live view shows 1-DOF runs only so far (simulation.dof = {sc.simulation.dof})")
    from ..live.orchestrate import LiveError, LiveOptions, netns_unavailable, run_live  # lazy: Numba

    stalls: dict = {}
    for spec in inject_stall or []:
        side, sep, rest = spec.partition(":")
        if side not in ("master", "slave") or not sep:
            raise CliError(f"--inject-stall {spec!r}: expected SIDE:AT_S:DURATION_S with SIDE master or slave")
        stalls.setdefault(side, []).append(rest)
    if netns:
        reason = netns_unavailable()
        if reason:
            raise CliError(f"--netns: {reason}")
    if not use_proxy and (outage or sc.channel != type(sc.channel)()):
        err_console.print("warning: --no-proxy: the scenario's channel (delay, loss, outage) is not applied", highlight=False)
    node_args = ["--watchdog", watchdog, "--ramp", ramp, "--spin", spin, "--rt-priority", rt_priority]
    for opt, v in (("--force-limit", force_limit), ("--velocity-limit", velocity_limit),
                   ("--force-norm-limit", force_norm_limit), ("--velocity-norm-limit", velocity_norm_limit)):
        if v is not None:  # else the nodes take the scenario's live.safety values
            node_args += [opt, v]
    fmt, style = check_figure_options(fmt, style)
    opts = LiveOptions(proxy=use_proxy, netns=netns, stalls=stalls, outage=outage, node_args=node_args,
                       figure_format=fmt, figure_style=style,
                       # one above the nodes: it does little work, and spinning nodes must not delay it
                       proxy_args=["--rt-priority", rt_priority + 1 if rt_priority > 0 else 0])
    out = out or Path("out") / sc.name / f"{name}-live"
    server = _view_server(view_port if view else None, sc, name, netns, opts)
    from ..live.orchestrate import _STOP_SIGNAL

    try:
        with _status_every(progress_interval(sc.simulation.duration_s), sc.simulation.duration_s):
            res = run_live(sc, name, out, opts)
    except LiveError as exc:
        raise CliError(str(exc)) from None
    except KeyboardInterrupt:  # before the nodes were up: nothing recorded
        status_line("terminated" if _STOP_SIGNAL[0] == "SIGTERM" else "interrupted")
        raise SystemExit(143 if _STOP_SIGNAL[0] == "SIGTERM" else 130) from None
    finally:
        if server is not None:
            server.close()
    rows = {f"{name} (live)": res.metrics}
    if compare_sim:
        from ..analysis.metrics import metrics  # lazy: Numba
        from ..engine.simulate import simulate  # lazy: Numba

        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            sim = simulate(sc, name, engine="reference")
        rows[f"{name} (simulation)"] = metrics(sim)
        write_json(out / "metrics-sim.json", rows[f"{name} (simulation)"])
    if as_json:
        print(json.dumps(res.metrics if not compare_sim else rows, indent=2))
    else:
        _print_live(rows, sc, res, out, fmt)
    if res.timing.get("interrupted"):
        # Ctrl-C (or SIGTERM, which live/orchestrate maps to the same stop): what the nodes recorded
        # was merged and written above; the exit code says the run did not go its full length
        status_line("interrupted: kept what the nodes recorded (trace.parquet, metrics.json, timing.json)")
        raise SystemExit(143 if res.timing.get("signal") == "SIGTERM" else 130)


def _view_server(port, sc, controller, netns, opts):
    """The live view's server (live/view.py) when --view is given; the nodes get --view-to."""
    if port is None:
        return None
    if netns:
        raise CliError("--view: not with --netns (the nodes in their namespaces cannot reach this process's loopback)")
    if not 0 <= port <= 65535:
        raise CliError(f"--view-port {port}: a port is 0..65535")
    try:
        from ..live.view import ViewServer  # lazy: foxglove-sdk (optional extra)

        import foxglove  # noqa: F401
    except ImportError:
        raise CliError("--view needs the optional extra: pip install 'passivelink[view]' (foxglove-sdk)") from None
    from ..controllers import get_controller  # lazy: Numba

    try:
        server = ViewServer(get_controller(controller).columns, sc.simulation.dt_s, port=port)
    except Exception as exc:  # the port is taken, or the server cannot start
        raise CliError(f"--view-port {port}: cannot start the WebSocket server ({exc})") from None
    opts.node_args += ["--view-to", server.feed_address]
    status_line(f"live view: ws://127.0.0.1:{server.port} (open it in Foxglove or Lichtblick: Open connection, Foxglove WebSocket)")
    return server


def _print_live(rows, sc, res, out, fmt="png"):
    console.print(metrics_table(rows, title=f"{sc.name}: {sc.simulation.duration_s:g} s live"))
    t = res.timing
    for side in ("master", "slave"):
        tm = t[side]["timing"]
        wl = tm["wake_late_s"]
        p99 = "-" if wl["p99"] is None else f"{wl['p99'] * 1e6:.0f} us"
        console.print(f"{side}: wake late p99 {p99}, overruns {tm['overruns']} ({tm['steps_skipped']} steps skipped), "
                      f"longest stall {tm['longest_stall_s'] * 1e3:.1f} ms, watchdog trips {t[side]['watchdog']['trips']}",
                      highlight=False)
    console.print(f"wrote {out}/trace.parquet, metrics.json, timing.json, figure.{fmt}", highlight=False)


def progress_interval(duration_s: float) -> float:
    """Seconds between `live`'s status lines: about three per run, at least 1 s, at most 5 s."""
    return min(5.0, max(1.0, duration_s / 3.0))


@contextmanager
def _status_every(interval_s: float, duration_s: float):
    """While the block runs, one line on stderr every interval_s of wall clock, so a live run is not
    silent: 'live: 10 s of 30 s' (since the command started the nodes; bring-up counts)."""
    done = threading.Event()
    t0 = time.monotonic()

    def tick():
        while not done.wait(interval_s):
            status_line(f"live: {time.monotonic() - t0:.0f} s of {duration_s:g} s")

    thread = threading.Thread(target=tick, name="live-status", daemon=True)
    thread.start()
    try:
        yield
    finally:
        done.set()
        thread.join()


def live_merge(
    master: Path = typer.Option(..., "--master", help="master.parquet written by 'passivelink node master'."),
    slave: Path = typer.Option(..., "--slave", help="slave.parquet written by 'passivelink node slave'."),
    proxy_log: Optional[Path] = typer.Option(None, "--proxy-log", help="The proxy's --log file (fills delay_fwd/delay_bwd)."),
    ages: str = typer.Option("auto", "--ages", help="T1/T2 from 'offset' (two machines: clock ages corrected by the nodes' clock-offset estimates), 'steps' (k - newest seq), 'clock' (one machine), or 'auto' (offset if both nodes recorded an estimate, else steps)."),
    match: str = typer.Option("steps", "--match", help="Pair master and slave rows by 'steps' (row k with row k: both started step 0 together, the --start-at rendezvous) or by 'time' (two machines whose wall clocks disagree: the slave rows shifted by the start skew the clock-offset estimates measure, when it exceeds their uncertainty + dt/2)."),
    out: Path = typer.Option(..., "--out", help="Output folder (trace.parquet, metrics.json, figure.png)."),
    as_json: bool = typer.Option(False, "--json", help="Print the metrics as JSON."),
    fmt: str = format_option(),
    style: Optional[str] = style_option(),
):
    """Merge node traces of a run on two machines into one live trace, with metrics and figure."""
    # lazy: Numba (metrics, merge), matplotlib (plots), pyarrow (the files)
    from ..analysis.metrics import metrics
    from ..analysis.plots import run_figure
    from ..core.io import check_output_dir, stage_outputs
    from ..live.merge import NodeFile, finite_clock_offsets, merge_node_files, read_for_analysis
    from ..live.proxy import ProxyLogError, open_proxy_log

    if ages not in ("auto", "offset", "steps", "clock"):
        raise CliError(f"--ages {ages!r}: allowed: auto, offset, steps, clock")
    if match not in ("steps", "time"):
        raise CliError(f"--match {match!r}: allowed: steps, time")
    fmt, style = check_figure_options(fmt, style)
    check_output_dir(out)
    # the node files are opened and checked here (metadata, digest); their rows are read in batches
    m, s = NodeFile(master), NodeFile(slave)
    if (m.source, s.source) != ("live-master", "live-slave"):
        raise CliError(f"--master/--slave: expected node traces (got sources {m.source!r}, {s.source!r})")
    if m.controller != s.controller:
        raise CliError(f"the nodes ran different controllers ({m.controller!r}, {s.controller!r})")
    plog, sessions = None, None
    if proxy_log is not None:
        try:
            plog, pmeta = open_proxy_log(proxy_log, "--proxy-log")
        except ProxyLogError as exc:
            raise CliError(str(exc)) from None
        sessions = (pmeta.get("report") or {}).get("sessions")
    has_offsets = all(finite_clock_offsets(nf) for nf in (m, s))
    if ages == "auto":
        ages = "offset" if has_offsets else "steps"
    if ages == "offset" and not all("clock_offset" in nf.columns for nf in (m, s)):
        raise CliError("--ages offset: the node traces have no clock-offset estimate (written by an older passivelink)")
    if match == "time" and not (has_offsets and all("t0_monotonic" in nf.info for nf in (m, s))):
        raise CliError("--match time: the node traces need a clock-offset estimate and their t0 (written by this "
                       "passivelink, the nodes having exchanged packets)")
    with stage_outputs(out) as tmp:  # made first, then moved into `out`: an error leaves nothing
        merged = merge_node_files(m, s, tmp / "trace.parquet", plog, info={"live": {"master": m.info, "slave": s.info},
                                                                           "ages": ages},
                                  ages=ages, proxy_sessions=sessions, match=match)
        tr = read_for_analysis(tmp / "trace.parquet", m.controller)
        res = metrics(tr)
        write_json(tmp / "metrics.json", res)
        run_figure(tr, tmp / f"figure.{fmt}", title=f"{m.scenario.name} - {m.controller} (live)", style=style)
    if as_json:
        print(json.dumps(res, indent=2))
    else:
        console.print(metrics_table({f"{m.controller} (live)": res}, title=m.scenario.name))
        rm = merged.row_match
        if rm.match == "time":
            console.print(f"rows matched by time: slave start skew {rm.skew_s * 1e3:.3f} ms +- {rm.uncertainty_s * 1e3:.3f} ms"
                          f" -> slave rows shifted by {rm.shift_steps} steps", highlight=False)
        console.print(f"wrote {out}/trace.parquet, metrics.json, figure.{fmt}", highlight=False)
