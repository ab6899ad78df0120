"""`passivelink device list|check|fake`: the hardware drivers and their conformance suite."""

from __future__ import annotations

import json
import math
import time
from typing import List, Optional

import typer

from .common import CliError, console, status_line

device_app = typer.Typer(no_args_is_help=True, rich_markup_mode=None,
                         help="Hardware device drivers: list them, run the conformance suite, start a protocol fake.")

FAKES = ("odrive-ascii", "udp-force", "ur-rtde")
# (position_scale_m, force_scale_N) of the fakes' devices: the odrive fake's capstan has a pitch of
# 10 mm per turn (devices/fakes.OdriveAsciiFake), so 0.01 m per turn and 2 pi / 0.01 N per N m
FAKE_CALIBRATION = {"odrive-ascii": (0.01, 2.0 * math.pi / 0.01), "udp-force": (1.0, 1.0), "ur-rtde": (1.0, 1.0)}


def _options(items: list[str] | None) -> dict:
    from ..scenario.loader import parse_value  # lazy: pydantic

    out = {}
    for item in items or []:
        k, sep, v = item.partition("=")
        if not sep or not k.strip():
            raise CliError(f"--option {item!r}: expected name=value")
        out[k.strip()] = parse_value(v.strip())
    return out


def _start_fake(driver: str, opts: dict):
    """The shipped fake of `driver`, and the options that point the driver at it."""
    from ..devices.fakes import OdriveAsciiFake, UdpForceFake  # lazy: sockets, threads
    from ..devices.ur_rtde_fake import UrRtdeFake

    if driver == "odrive-ascii":
        fake = OdriveAsciiFake()
        return fake, {**opts, "port": fake.path}
    if driver == "udp-force":
        fake = UdpForceFake(watchdog_s=float(opts.get("watchdog_s", 0.1)))
        return fake, {**opts, "host": fake.address[0], "port": fake.address[1]}
    if driver == "ur-rtde":
        from ..devices import load_driver
        from ..devices.base import validate_options
        from ..plants.base import PlantConfigError

        try:  # the options first (the fake takes some of them): a bad one is the one-line error
            o = validate_options(load_driver(driver), {"host": "127.0.0.1", **opts}, "--option")
        except PlantConfigError as exc:
            raise CliError(str(exc)) from None
        # the fake's program gets the driver's axis, register and watchdog, as a user sets them in the URScript
        fake = UrRtdeFake(axis=o.axis, register=o.register_number, watchdog_s=o.watchdog_s)
        return fake, {**opts, "host": fake.address[0], "port": fake.address[1]}
    raise CliError(f"--fake: passivelink ships fakes of {', '.join(FAKES)} only (not {driver!r})")


@device_app.command("list")
def list_drivers(as_json: bool = typer.Option(False, "--json", help="Print the list as JSON.")):
    """The registered drivers (shipped, and entry points of group passivelink.devices) and their options."""
    from ..devices import BUILTIN, driver_names, load_driver
    from ..plants.base import PlantConfigError

    rows = []
    for name in driver_names():
        try:
            cls = load_driver(name)
            opts = {k: (None if f.is_required() else f.default) for k, f in cls.Options.model_fields.items()}
            rows.append({"driver": name, "source": "shipped" if name in BUILTIN else "entry point", "options": opts})
        except PlantConfigError as exc:
            rows.append({"driver": name, "source": "shipped" if name in BUILTIN else "entry point", "error": str(exc)})
    if as_json:
        print(json.dumps(rows, indent=2))
        return
    for r in rows:
        opts = r.get("error") or ", ".join(f"{k}={'(required)' if v is None else v}" for k, v in r["options"].items()) or "no options"
        console.print(f"{r['driver']:14s} {r['source']:12s} {opts}", highlight=False, markup=False)


@device_app.command("check")
def check(
    driver: str = typer.Argument(..., help="Registered driver name (passivelink device list)."),
    option: Optional[List[str]] = typer.Option(None, "--option", metavar="NAME=VALUE", help="A driver option (repeatable)."),
    force_limit: float = typer.Option(1.0, "--force-limit", help="Force limit [N] the clamping check commands 10x beyond."),
    test_force: float = typer.Option(0.2, "--test-force", help="Push [N] of the sign check (the device must be free to move a few mm)."),
    sign: int = typer.Option(1, "--calibration-sign", help="Calibration sign of the axis (+1 or -1)."),
    position_scale: Optional[float] = typer.Option(None, "--position-scale", help="Metres per device position unit (default 1; with --fake the fake's)."),
    force_scale: Optional[float] = typer.Option(None, "--force-scale", help="Newtons per device force unit (default 1; with --fake the fake's)."),
    fake: bool = typer.Option(False, "--fake", help=f"Run against passivelink's fake of the device ({', '.join(FAKES)}): no hardware."),
    as_json: bool = typer.Option(False, "--json", help="Print the results as JSON."),
):
    """Run the conformance suite against DRIVER: sign and units, clamping, coast, close, watchdog, latency.

    Exit 0 if every check passes or is skipped, 1 if one fails, 2 on bad options.
    """
    fake_cal = FAKE_CALIBRATION.get(driver, (1.0, 1.0)) if fake else (1.0, 1.0)
    position_scale = fake_cal[0] if position_scale is None else position_scale
    force_scale = fake_cal[1] if force_scale is None else force_scale
    for what, v, ok in (("--force-limit", force_limit, force_limit > 0 and math.isfinite(force_limit)),
                        ("--test-force", test_force, test_force > 0 and math.isfinite(test_force)),
                        ("--position-scale", position_scale, position_scale > 0 and math.isfinite(position_scale)),
                        ("--force-scale", force_scale, force_scale > 0 and math.isfinite(force_scale)),
                        ("--calibration-sign", sign, sign in (1, -1))):
        if not ok:
            raise CliError(f"{what} {v!r}: must be {'+1 or -1' if what == '--calibration-sign' else 'a finite number > 0'}")
    if test_force >= force_limit:
        raise CliError(f"--test-force {test_force:g}: must be below --force-limit {force_limit:g}")
    from ..devices import make_driver  # lazy: pydantic, the driver's dependencies
    from ..devices.conformance import run_suite
    from ..scenario.config import Calibration

    opts = _options(option)
    cal = Calibration(sign=sign, position_scale_m=position_scale, force_scale_N=force_scale)
    server = None
    if fake:
        server, opts = _start_fake(driver, opts)
    try:
        make_driver(driver, opts, cal, force_limit, where="--option").close()  # bad options: exit 2 now
        status_line(f"checking {driver} ({'fake device' if fake else 'the device'}); it must be free to move")
        t0 = time.perf_counter()
        results = run_suite(lambda: make_driver(driver, opts, cal, force_limit, where="--option"),
                            force_limit, test_force)
        wall = time.perf_counter() - t0
    finally:
        if server is not None:
            server.close()
    failed = [c for c in results if c.status == "fail"]
    if as_json:
        print(json.dumps({"driver": driver, "fake": fake, "wall_s": wall, "passed": not failed,
                          "checks": [{"name": c.name, "status": c.status, "detail": c.detail, "values": c.values}
                                     for c in results]}, indent=2, default=float))
    else:
        for c in results:
            console.print(f"{c.status.upper():4s}  {c.name:9s} {c.detail}", highlight=False, markup=False, soft_wrap=True)
        console.print(f"{driver}: {'conforms' if not failed else f'{len(failed)} check(s) failed'}", highlight=False, markup=False)
    if failed:
        raise typer.Exit(1)


@device_app.command("fake")
def run_fake(
    driver: str = typer.Argument(..., help=f"The device to fake: {', '.join(FAKES)}."),
    duration: float = typer.Option(0.0, "--duration", help="Stop after this long [s] (0: until Ctrl-C)."),
):
    """Serve passivelink's fake of a device (a pty for odrive-ascii, a UDP port for udp-force, a TCP port for ur-rtde) and
    print the driver options that reach it."""
    if not (duration >= 0 and math.isfinite(duration)):
        raise CliError(f"--duration {duration!r}: must be a finite number >= 0")
    server, opts = _start_fake(driver, {})
    try:
        print(json.dumps({"driver": driver, "options": {k: v for k, v in opts.items()}}), flush=True)
        t_end = time.monotonic() + duration if duration else math.inf
        while time.monotonic() < t_end:
            time.sleep(min(0.1, max(0.0, t_end - time.monotonic())))
    except KeyboardInterrupt:
        pass
    finally:
        server.close()


def register(app: typer.Typer) -> None:
    """Add `device list|check|fake` to the CLI (cli/main.py)."""
    app.add_typer(device_app, name="device")
