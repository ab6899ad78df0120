"""The conformance suite every driver must pass (`passivelink device check DRIVER`).

Run against a device that is free to move a little along its axis (a few millimetres) with nothing
in the way. `run_suite(open_driver)` calls `open_driver()` for a fresh driver instance whenever a
check needs one and returns one `Check` per item, in this order:

1. columns   log_columns start with "x", "v"; log_values has one finite value per column after a
             command.
2. sign      a commanded +F moves the device toward +x (and -F back toward -x): the position rises
             over the push; units: the velocity it reports agrees with the difference of its
             positions (m and m/s of one axis) within a factor 2 (median over the readings'
             intervals; unit mistakes are factors of 2 pi, 10 or 1000).
3. clamping  a command 10x beyond the force limit applies exactly the limit, both signs (the returned
             force, and the force the device reports if it can).
4. coast     `coast` keeps the last command rendered (returns it) and sends nothing new.
5. close     a fresh instance applies a force and is closed: the device then applies zero force
             (asked of the closed instance if it can still answer, else of another fresh one before
             it commands anything).
6. watchdog  no command for 1.5x the driver's declared `watchdog_s`: the device applies zero force
             by itself. A driver that declares no watchdog fails.
7. latency   read and command round trips measured (p50, p99, max over `latency_samples` calls);
             reported, not judged (a machine's load is not the driver's fault).

A check the driver cannot be asked about (it reports no applied force) is "skip", with why.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np


@dataclass
class Check:
    name: str
    status: str  # "pass", "fail" or "skip"
    detail: str
    values: dict = field(default_factory=dict)


def _periods(dev, n, dt, f0, start=0):
    """n control periods of F = f0 (a pure force command); returns the readings."""
    xs, vs, ts = [], [], []
    t_next = time.monotonic()
    for k in range(start, start + n):
        x, v = dev.read(k)
        ts.append(time.monotonic())
        xs.append(x)
        vs.append(v)
        dev.command(k, f0, 0.0, 0.0)
        t_next += dt
        pause = t_next - time.monotonic()
        if pause > 0:
            time.sleep(pause)
    return np.array(xs), np.array(vs), np.array(ts)


def _guard(name, fn) -> Check:
    try:
        return fn()
    except Exception as exc:  # a driver under test may raise anything: that is a failed check
        return Check(name, "fail", f"raised {type(exc).__name__}: {exc}")


def run_suite(open_driver, force_limit_N: float, test_force_N: float, dt: float = 0.002,
              push_s: float = 0.1, latency_samples: int = 200) -> list[Check]:
    """Run every check; see the module docstring. test_force_N: the push of the sign check."""
    checks: list[Check] = []
    dev = open_driver()
    try:
        checks.append(_guard("columns", lambda: _columns(dev, dt)))
        checks.append(_guard("sign", lambda: _sign(dev, dt, test_force_N, push_s)))
        checks.append(_guard("clamping", lambda: _clamping(dev, force_limit_N)))
        checks.append(_guard("coast", lambda: _coast(dev)))
        checks.append(_guard("latency", lambda: _latency(dev, latency_samples)))
        checks.append(_guard("watchdog", lambda: _watchdog(dev, test_force_N)))
    finally:
        checks.append(_guard("close", lambda: _close(dev, open_driver, test_force_N)))
    order = ["columns", "sign", "clamping", "coast", "close", "watchdog", "latency"]
    return sorted(checks, key=lambda c: order.index(c.name))


def _columns(dev, dt):
    cols = tuple(dev.log_columns)
    if cols[:2] != ("x", "v"):
        return Check("columns", "fail", f"log_columns {cols} must start with 'x', 'v'")
    dev.read(0)
    dev.command(0, 0.0, 0.0, 0.0)
    vals = tuple(dev.log_values())
    if len(vals) != len(cols):
        return Check("columns", "fail", f"log_values has {len(vals)} values for {len(cols)} columns {cols}")
    bad = [c for c, v in zip(cols, vals) if not math.isfinite(v)]
    if bad:
        return Check("columns", "fail", f"non-finite after a command: {', '.join(bad)}")
    return Check("columns", "pass", f"logs {', '.join(cols)}", {"columns": list(cols)})


def _sign(dev, dt, f, push_s):
    n = max(5, int(round(push_s / dt)))
    xs, vs, ts = _periods(dev, n, dt, +f)
    rise = xs[-1] - xs[0]
    xs2, vs2, ts2 = _periods(dev, n, dt, -f, start=n)
    fall = xs2[-1] - xs2[0]
    _periods(dev, 2, dt, 0.0, start=2 * n)
    # units: per interval between two readings, the displacement the reported velocity gives
    # (trapezoid over this process's clock) against the position difference; the median over the
    # intervals that came on time, since the device samples on its own clock and this process may
    # be scheduled late (a stall makes one interval's trapezoid a poor integral, not the median)
    gaps = np.diff(ts)
    dx = np.diff(xs)
    ok = (gaps <= 3.0 * dt) & (dx != 0)
    per = 0.5 * (vs[1:] + vs[:-1])[ok] * gaps[ok] / dx[ok]
    ratio = float(np.median(per)) if per.size else float("nan")
    values = {"push_N": f, "rise_m": float(rise), "fall_m": float(fall), "velocity_ratio": ratio}
    if not (rise > 0 and fall < 0):
        return Check("sign", "fail", f"+{f:g} N moved x by {rise:+.3g} m, -{f:g} N by {fall:+.3g} m "
                     "(expected + then -: flip calibration.sign?)", values)
    if not (0.5 <= ratio <= 2.0):
        return Check("sign", "fail", f"reported velocity / position difference = {ratio:.3g} (expected 1: "
                     "position and velocity in the same units?)", values)
    return Check("sign", "pass", f"+{f:g} N: x {rise * 1e3:+.3g} mm; -{f:g} N: x {fall * 1e3:+.3g} mm; "
                 f"v / (dx/dt) = {ratio:.3f}", values)


def _clamping(dev, limit):
    if not math.isfinite(limit):
        return Check("clamping", "skip", "no force limit given (--force-limit)")
    out = []
    for sign in (+1.0, -1.0):
        dev.read(0)
        f = dev.command(0, sign * 10.0 * limit, 0.0, 0.0)
        reported = dev.applied_force() if hasattr(dev, "applied_force") else None
        dev.command(0, 0.0, 0.0, 0.0)
        out.append((f, reported))
    values = {"returned_N": [o[0] for o in out], "reported_N": [o[1] for o in out]}
    for (f, rep), sign in zip(out, (1.0, -1.0)):
        if f != sign * limit:
            return Check("clamping", "fail", f"command {sign * 10 * limit:+g} N returned {f:+g} N, not {sign * limit:+g}", values)
        if rep is not None and abs(rep) > limit * (1 + 1e-6):
            return Check("clamping", "fail", f"the device reports {rep:+g} N applied beyond the limit {limit:g} N", values)
    how = "returned and reported" if out[0][1] is not None else "returned (the device reports no applied force)"
    return Check("clamping", "pass", f"+-10x the limit -> +-{limit:g} N ({how})", values)


def _coast(dev):
    dev.read(0)
    f = dev.command(0, 0.01, 0.0, 0.0)
    g = dev.coast(1)
    dev.command(2, 0.0, 0.0, 0.0)
    if g != f:
        return Check("coast", "fail", f"coast returned {g!r}, the last command rendered {f!r}")
    return Check("coast", "pass", "keeps the last command")


def _latency(dev, n):
    rd, cm = [], []
    for k in range(n):
        t0 = time.perf_counter()
        dev.read(k)
        t1 = time.perf_counter()
        dev.command(k, 0.0, 0.0, 0.0)
        t2 = time.perf_counter()
        rd.append(t1 - t0)
        cm.append(t2 - t1)

    def stats(a):
        a = np.array(a)
        return {"p50_s": float(np.percentile(a, 50)), "p99_s": float(np.percentile(a, 99)), "max_s": float(a.max())}

    values = {"read": stats(rd), "command": stats(cm), "samples": n}
    us = lambda s: f"{s * 1e6:.0f} us"  # noqa: E731
    return Check("latency", "pass", f"read p50 {us(values['read']['p50_s'])} p99 {us(values['read']['p99_s'])}; "
                 f"command p50 {us(values['command']['p50_s'])} p99 {us(values['command']['p99_s'])}", values)


def _watchdog(dev, f):
    wd = getattr(dev, "watchdog_s", None)
    if wd is None:
        return Check("watchdog", "fail", "the driver declares no device watchdog (watchdog_s)")
    if not hasattr(dev, "applied_force") or dev.applied_force() is None:
        return Check("watchdog", "skip", "the device reports no applied force")
    dev.read(0)
    dev.command(0, f, 0.0, 0.0)
    before = dev.applied_force()
    time.sleep(1.5 * wd)
    after = dev.applied_force()
    values = {"watchdog_s": wd, "before_N": before, "after_N": after}
    if before == 0.0:
        return Check("watchdog", "fail", f"the device did not apply the commanded {f:g} N", values)
    if after != 0.0:
        return Check("watchdog", "fail", f"still {after:g} N applied {1.5 * wd:g} s after the last command", values)
    return Check("watchdog", "pass", f"{before:g} N -> 0 N within {1.5 * wd:g} s of silence", values)


def _close(dev, open_driver, f):
    dev.close()  # the instance the other checks used (possibly disarmed by the watchdog check)
    fresh = open_driver()
    fresh.read(0)
    fresh.command(0, f, 0.0, 0.0)  # close must zero a force that is applied
    before = fresh.applied_force()
    if before is None:
        fresh.close()
        return Check("close", "skip", "the device reports no applied force")
    fresh.close()
    try:
        after = fresh.applied_force()
        how = "the closed instance"
    except Exception:  # its connection is closed: ask another instance before it commands anything
        other = open_driver()
        try:
            after = other.applied_force()
            how = "a fresh instance"
        finally:
            other.close()
    values = {"before_N": before, "after_N": after}
    if before == 0.0:
        return Check("close", "fail", f"the device did not apply the commanded {f:g} N", values)
    if after != 0.0:
        return Check("close", "fail", f"{after:g} N applied after close ({how})", values)
    return Check("close", "pass", f"{before:g} N -> 0 N after close (asked {how})", values)
