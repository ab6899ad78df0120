"""Bad input for the CLI, generated from the scenario models: every case must be refused cleanly.

`cases(inputs)` returns Case(group, argv) items; for every one the CLI must exit with 2, print
exactly one line on stderr (starting with "error: "), no traceback, and write nothing. The cases are
made the way a hostile user would try them, and programmatically from the pydantic models
(scenario/config.py), so a new field is attacked as soon as it exists:

  - fields: every numeric field (union members and list items included) set just beyond each end
    of its Range, to NaN/inf, to 1e308/5e-324, to a wrong type (string, boolean, array, table);
    integers to a fraction and to 2**63/2**64; literals and flags to a bogus value; strings
    (name, controller, paths) to what breaks a path (NUL, '/', '..', 300 characters). Each goes in
    through `--set` on a built-in scenario and, for a share of them, through a TOML file;
  - set: malformed `--set` strings (a path through a value, line breaks, bad indices, empty parts);
  - toml: scenario files that are not UTF-8 TOML (binary, UTF-16, Latin-1, NUL bytes, a folder,
    nesting 10,000 deep, bad syntax);
  - csv: delay traces and reference CSVs with NaN/inf, time going back, missing columns, short
    rows, binary or UTF-16 content;
  - parquet: inputs to `export`, `compare --trace` and `live-merge` that are not Parquet, are
    truncated, bit-flipped in the footer, another program's Parquet, or ours with the embedded
    metadata broken (not JSON, missing keys, wrong types, an invalid scenario, unknown controller);
  - out: `--out` that is an existing file, under a file, NUL, too long, on a read-only file system;
  - sweep: seeds past int64, too many runs, too many scenario-steps, grids that overflow.

The expected outcome is worked out from how a case is made (it is bad by construction), never by
asking the validator.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import random
import typing
from dataclasses import dataclass
from pathlib import Path

import tomli_w
from pydantic import BaseModel

from passivelink.scenario import config as cfg

BASE = "free-motion"  # the built-in scenario the --set cases start from


@dataclass(frozen=True)
class Case:
    group: str
    argv: tuple[str, ...]

    def __str__(self):
        return f"[{self.group}] passivelink {' '.join(map(repr, self.argv))}"


# --- walking the models --------------------------------------------------------------------------
@dataclass(frozen=True)
class FieldSpot:
    """A field reachable from Scenario: its dotted key and the --set items that make it exist."""

    path: str
    setup: tuple[tuple[str, object], ...]  # (dotted key, value) applied before the field's own
    annotation: object
    model: type


def _members(tp) -> list[type[BaseModel]]:
    if isinstance(tp, type) and issubclass(tp, BaseModel):
        return [tp]
    out = []
    for a in typing.get_args(tp):
        out += _members(a)
    return out


def _range_in(tp) -> cfg.Range | None:
    """The config.Range of an annotation (through Optional / Annotated)."""
    if typing.get_origin(tp) is typing.Annotated:
        for m in typing.get_args(tp)[1:]:
            if isinstance(m, cfg.Range):
                return m
    for a in typing.get_args(tp):
        r = _range_in(a)
        if r is not None:
            return r
    return None


def _base_type(tp):
    """float, int, bool, str, Path, a Literal's values (tuple), or None for tables."""
    origin = typing.get_origin(tp)
    if origin is typing.Annotated:
        return _base_type(typing.get_args(tp)[0])
    if origin is typing.Literal:
        return tuple(typing.get_args(tp))
    if origin in (typing.Union, getattr(__import__("types"), "UnionType", None)):
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        return _base_type(args[0]) if len(args) == 1 else None
    if tp in (float, int, bool, str, Path):
        return tp
    return None


# a minimal valid table for list items and union members whose fields are required
_REQUIRED = {cfg.Move: {"duration_s": 1.0}, cfg.Moves: {"segments": [{"duration_s": 1.0}]},
             cfg.CsvReference: {"path": "ref.csv"}, cfg.TraceDelay: {"path": "delay.csv"},
             cfg.Sinusoids: {"amplitude_m": [0.01], "frequency_hz": [0.5]},
             cfg.Waypoints: {"points": [{"to_m": [0.01], "move_s": 1.0}]}, cfg.Waypoint: {"to_m": [0.01], "move_s": 1.0},
             cfg.CsvPath: {"path": "ref.csv"}, cfg.Obstacle: {"center_m": [0.5], "radius_m": 0.01}}


def _kind_of(model) -> str | None:
    f = model.model_fields.get("kind")
    return None if f is None else f.default


def field_spots(model=cfg.Scenario, prefix: str = "", setup=()) -> list[FieldSpot]:
    """Every leaf field of the scenario, with what must be set first for it to exist."""
    out = []
    for name, f in model.model_fields.items():
        path = prefix + name
        tp = f.annotation
        members = _members(tp)
        if members and typing.get_origin(tp) is list:
            (m,) = members
            item = dict(_REQUIRED.get(m, {}))
            out += field_spots(m, f"{path}.0.", setup + ((path, [item]),))
        elif members:
            for m in members:
                kind = _kind_of(m)
                if kind is None:
                    out += field_spots(m, f"{path}.", setup)
                else:
                    table = {"kind": kind, **_REQUIRED.get(m, {})}
                    out += field_spots(m, f"{path}.", setup + ((path, table),))
        elif name != "kind":
            out.append(FieldSpot(path, setup, tp, model))
    return out


# --- bad values of a field -----------------------------------------------------------------------
NAN, INF = float("nan"), float("inf")


def bad_numbers(r: cfg.Range, is_int: bool) -> list[object]:
    """Values outside Range r (each is bad by construction)."""
    vals: list[object] = []
    if is_int:
        lo, hi = int(r.low), int(r.high)
        vals += [lo - 1, hi + 1, 2**63, 2**64, -(2**63) - 1, 1.5, lo + 0.5]
    else:
        lo, hi = float(r.low), float(r.high)
        vals += [lo if r.low_open else math.nextafter(lo, -INF), lo - max(1.0, abs(lo)), -1e308,
                 hi if r.high_open else math.nextafter(hi, INF), hi * 10 if hi > 0 else hi + 1, 1e308, NAN, -INF]
        if not r.inf_ok:
            vals.append(INF)
        if lo > 0:
            vals += [0.0, 5e-324]
    vals += ["abc", True, [1.0], {"a": 1}]  # wrong types
    return vals


def _list_depth(tp) -> int:
    """How many lists deep the numbers of a field are (0 scalar, 1 a vector, 2 a matrix)."""
    origin = typing.get_origin(tp)
    if origin is typing.Annotated:
        return _list_depth(typing.get_args(tp)[0])
    if origin is list:
        return 1 + _list_depth(typing.get_args(tp)[0])
    if origin in (typing.Union, getattr(__import__("types"), "UnionType", None)):
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        return _list_depth(args[0]) if len(args) == 1 else 0
    return 0


def bad_values(spot: FieldSpot) -> list[object]:
    name = spot.path.rsplit(".", 1)[-1]
    r = cfg.field_range(spot.model, name) or _range_in(spot.annotation)
    base = _base_type(spot.annotation)
    depth = _list_depth(spot.annotation)
    if r is not None and depth:  # a vector or matrix of numbers: one bad entry, or not a list
        vals = bad_numbers(r, False)
        for _ in range(depth):
            vals = [[v] for v in vals]
        return vals + [1.0]
    if r is not None:
        return bad_numbers(r, base is int)
    if base is bool:
        return ["yes", 1, 0.0, [True]]
    if isinstance(base, tuple):  # a Literal
        if all(isinstance(v, str) for v in base):
            return ["no-such-value", 7, [base[0]]]
        return ["seven", 0, 2, [base[0]]]
    if base is Path:
        return ["bad\x00path.csv", "", "x" * 5000, 3, ["a.csv"]]
    if base is str:
        if spot.path == "name":
            return ["", ".", "..", "a/b", "a\\b", "a\x00b", "tab\there", "x" * 300, 42]
        if spot.path == "controller":
            return ["", "no-such-controller", "x" * 300, "pro\x00posed", 1]
        return ["x" * 10_001, 1, ["a"]]
    return []


def toml_value(v) -> str:
    """A value as inline TOML source text (what a user types after --set KEY=)."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return "nan" if math.isnan(v) else ("inf" if v == INF else "-inf" if v == -INF else repr(v))
    if isinstance(v, str):
        return json.dumps(v, ensure_ascii=False)  # JSON's escapes are TOML's (\", \\, \n, \uXXXX)
    if isinstance(v, list):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{k} = {toml_value(x)}" for k, x in v.items()) + "}"
    raise TypeError(v)


# --- files ---------------------------------------------------------------------------------------
def _nested(data: dict, dotted: str, value) -> None:
    keys = dotted.split(".")
    node = data
    for k, nxt in zip(keys, keys[1:]):
        if isinstance(node, list):
            node = node[int(k)]
            continue
        node = node.setdefault(k, [] if nxt.isdigit() else {})
    last = keys[-1]
    if isinstance(node, list):
        node[int(last):int(last) + 1] = [value]
    else:
        node[last] = value


def scenario_file(path: Path, items) -> Path:
    """A TOML scenario file with `items` ((dotted key, value), in order) on top of the defaults."""
    data: dict = {}
    for k, v in items:
        _nested(data, k, v)
    path.write_text(tomli_w.dumps(data), encoding="utf-8")
    return path


CSV_CASES = {  # name: content (text, or bytes for encodings other than UTF-8)
    "nan_t": "t,delay_s\n0,0.05\nnan,0.06\n", "inf_t": "t,delay_s\n0,0.05\ninf,0.06\n",
    "neg_inf_t": "t,delay_s\n-inf,0.05\n0,0.06\n", "nan_delay": "t,delay_s\n0,nan\n1,0.05\n",
    "inf_delay": "t,delay_s\n0,inf\n", "neg_delay": "t,delay_s\n0,-0.01\n", "back_t": "t,delay_s\n0,0.05\n1,0.05\n0.5,0.05\n",
    "same_t": "t,delay_s\n0,0.05\n0,0.06\n", "no_column": "time,d\n0,0.05\n", "header_only": "t,delay_s\n",
    "empty": "", "short_row": "t,delay_s\n0,0.05\n1\n", "text": "t,delay_s\n0,fast\n",
    "nan_only": "delay_s\nnan\n", "binary": b"\x89PNG\r\n\x1a\n\x00\x00\xff\xfe\x00",
    "utf16": "t,delay_s\n0,0.05\n".encode("utf-16"), "latin1": "t,delay_s\n0,0.05\n# d\xe9lai\n".encode("latin-1"),
    "nul": b"t,delay_s\n0,0.0\x005\n", "quote": 't,delay_s\n0,"0.05\n1,0.06\n', "huge_number": "t,delay_s\n0,1e999\n",
}
REF_CASES = {  # reference CSVs (columns t, x)
    "nan_x": "t,x\n0,0\n1,nan\n", "inf_x": "t,x\n0,inf\n", "nan_t": "t,x\n0,0\nnan,0\n", "back_t": "t,x\n0,0\n1,0\n0.5,0\n",
    "no_x": "t,y\n0,0\n", "binary": b"\x00\x01\x02\xff", "utf16": "t,x\n0,0\n".encode("utf-16"), "empty": "",
    "short_row": "t,x\n0\n", "text": "t,x\n0,left\n",
}
TOML_CASES = {
    "binary": bytes(range(256)), "utf16": '[simulation]\nduration_s = 1.0\n'.encode("utf-16"),
    "utf16be": '[simulation]\nduration_s = 1.0\n'.encode("utf-16-be"),
    "latin1": 'name = "d\xe9lai"\n'.encode("latin-1"), "nul": b'name = "a"\x00\n', "syntax": "[simulation\nduration_s = 1\n",
    "duplicate": "name = 'a'\nname = 'b'\n", "deep": "v = " + "[" * 10_000 + "]" * 10_000 + "\n",
    "unknown_top": "bogus = 1\n", "not_table": "simulation = 3\n", "png": b"\x89PNG\r\n\x1a\n" + bytes(64),
    "gzip": b"\x1f\x8b\x08\x00" + bytes(32), "bom_utf32": "name='a'\n".encode("utf-32"),
    "crlf_bad": "[simulation]\r\nduration_s = \r\n",
}


def _write(path: Path, content) -> Path:
    if isinstance(content, bytes):
        path.write_bytes(content)
    else:
        path.write_text(content, encoding="utf-8")
    return path


def parquet_inputs(d: Path) -> dict[str, Path]:
    """Parquet (and not) files that are not usable traces, by name."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    from passivelink.engine.simulate import simulate
    from passivelink.scenario.loader import load_scenario, to_toml

    d.mkdir(parents=True, exist_ok=True)
    good = simulate(load_scenario(BASE, ["simulation.duration_s=0.05"]))
    good_path = good.to_parquet(d / "good.parquet")
    raw = good_path.read_bytes()
    meta = good.meta()
    out: dict[str, Path] = {}

    def ours(name, meta_bytes=None, table=None):
        t = table if table is not None else pq.read_table(good_path)
        md = {b"passivelink": meta_bytes} if meta_bytes is not None else None
        p = d / f"{name}.parquet"
        pq.write_table(t.replace_schema_metadata(md), p)
        out[name] = p

    out["csv_text"] = _write(d / "csv_text.parquet", "t,x\n0,0\n")
    out["empty_file"] = _write(d / "empty_file.parquet", b"")
    out["random"] = _write(d / "random.parquet", random.Random(1).randbytes(4096))
    out["magic_only"] = _write(d / "magic_only.parquet", b"PAR1PAR1")
    out["truncated_half"] = _write(d / "truncated_half.parquet", raw[:len(raw) // 2])
    out["truncated_tail"] = _write(d / "truncated_tail.parquet", raw[:-9])
    out["no_footer_magic"] = _write(d / "no_footer_magic.parquet", raw[:-4] + b"XXXX")
    flen = int.from_bytes(raw[-8:-4], "little")
    out["footer_len"] = _write(d / "footer_len.parquet", raw[:-8] + (flen * 1000).to_bytes(4, "little") + b"PAR1")
    out["footer_zero"] = _write(d / "footer_zero.parquet", raw[:-8] + bytes(4) + b"PAR1")
    out["utf16"] = _write(d / "utf16.parquet", "PAR1".encode("utf-16"))
    pq.write_table(pa.table({"t": [0.0, 1.0]}), d / "plain.parquet")
    out["plain"] = d / "plain.parquet"
    ours("meta_not_json", b"\xff\xfe not json")
    ours("meta_list", json.dumps([1, 2]).encode())
    ours("meta_no_scenario", json.dumps({k: v for k, v in meta.items() if k != "scenario_toml"}).encode())
    ours("meta_no_controller", json.dumps({k: v for k, v in meta.items() if k != "controller"}).encode())
    ours("meta_bad_types", json.dumps({**meta, "diverged": "no", "info": 3}).encode())
    ours("meta_controller_int", json.dumps({**meta, "controller": 7}).encode())
    ours("meta_unknown_controller", json.dumps({**meta, "controller": "pid"}).encode())
    ours("meta_bad_toml", json.dumps({**meta, "scenario_toml": "[simulation\n"}).encode())
    bad_sc = to_toml(good.scenario).replace("mass_kg = 0.01", "mass_kg = -1.0")
    ours("meta_invalid_scenario", json.dumps({**meta, "scenario_toml": bad_sc}).encode())
    ours("meta_deep_toml", json.dumps({**meta, "scenario_toml": "v = " + "[" * 5000 + "]" * 5000}).encode())
    t = pq.read_table(good_path)
    ours("string_column", json.dumps(meta).encode(),
         t.append_column("label", pa.array(["x"] * t.num_rows)))
    ours("no_t_column", json.dumps(meta).encode(), t.drop(["t"]))
    ours("no_columns", json.dumps(meta).encode(), pa.table({}))
    nested = t.append_column("nested", pa.array([[1.0]] * t.num_rows))
    ours("list_column", json.dumps(meta).encode(), nested)
    out["folder"] = d / "folder.parquet"
    out["folder"].mkdir(exist_ok=True)
    pq.write_table(t, out["folder"] / "part-0.parquet")  # pyarrow would read a folder as a dataset
    out["missing"] = d / "missing.parquet"
    # a flipped bit in a data page: the page checksum must catch it
    flipped = bytearray(raw)
    flipped[200] ^= 0x10
    out["page_bit_flip"] = _write(d / "page_bit_flip.parquet", bytes(flipped))
    out["good"] = good_path
    # node traces as `node master` / `node slave` write them (sources live-master / live-slave)
    for side in ("master", "slave"):
        node = dataclasses.replace(good, source=f"live-{side}")
        out[f"node_{side}"] = node.to_parquet(d / f"node-{side}.parquet")
    return out


# --- the cases -----------------------------------------------------------------------------------
def field_cases(inputs: Path) -> list[Case]:
    """Every field's bad values through --set on BASE, and 1 in 3 through a TOML file as well."""
    out = []
    files = inputs / "fields"
    files.mkdir(parents=True, exist_ok=True)
    commands = [("run", "--no-figure"), ("show",), ("compare", "-c", "direct"), ("sweep", "--no-plots")]
    n = 0
    for spot in field_spots():
        for v in bad_values(spot):
            # show and compare -c do not use the scenario's controller; run does
            cmd = commands[0] if spot.path == "controller" else commands[n % len(commands)]
            sets = [f"{k}={toml_value(x)}" for k, x in spot.setup] + [f"{spot.path}={toml_value(v)}"]
            argv = [cmd[0], BASE, *cmd[1:]]
            for item in sets:
                argv += ["--set", item]
            out.append(Case("field values", tuple(argv)))
            if n % 3 == 0:
                f = scenario_file(files / f"case-{n}.toml", [*spot.setup, (spot.path, v)])
                out.append(Case("field values (file)", (cmd[0], str(f), *cmd[1:])))
            n += 1
    return out


def set_cases() -> list[Case]:
    bad = ["name.x.y=1", "environment.walls.0.position_m.x.y=1", "simulation.duration_s.x=1",
           "simulation.seed=1\nfoo=2", "name=\"a\"\nsimulation.seed=3", "simulation.seed=1\r2", "simulation\n.seed=1",
           "=1", " =1", "simulation.seed", "simulation..seed=1", ".seed=1", "simulation.=1",
           "environment.walls.5.position_m=0.1", "environment.walls.x.position_m=0.1", "environment.walls.-1=1",
           "environment.walls.99999999999999999999.position_m=1", "environment.walls.٣.position_m=1",
           "environment.walls.1e3.position_m=1", "environment.walls=[{},{},{},{},{}]", "environment.walls={}",
           "operator.forces.0=3", "operator.forces=3", "master=[1]", "master.mass_kg=[[[[1]]]]",
           "simulation.seed=" + "[" * 5000, "master.mass_kg=" + "1" * 5000, "master.mass_kg=0x10000000000",
           "master.mass_kg=1_0_0_0_0_0_0_0", "simulation.seed=9223372036854775808", "simulation.seed=-1",
           "simulation.seed=1.5", "simulation.seed=\"1\"", "master.mass_kg=\x00", "name=\"\\u0000\"",
           "channel.forward.delay.kind=\"uniform\"", "channel.forward.loss={kind=\"gilbert-elliott\",p_good_to_bad=2}",
           "channel.forward=[]", "gains.tdot_bound=1", "gains.tdot_bound=1.0", "simulation.physics_substeps=1001",
           "simulation.duration_s=1e-300", "simulation.dt_s=5e-324", "simulation.duration_s=1e308",
           "channel.max_delay_s=1e6", "gains.tdpa_initial_energy_J=1e308",
           "channel.max_delay_s=3600 --set simulation.dt_s=1e-6"]
    out = []
    for i, s in enumerate(bad):
        argv = ["run" if i % 2 else "show", BASE]
        for part in s.split(" --set "):
            argv += ["--set", part]
        out.append(Case("--set", tuple(argv)))
    # combined sizes (each field valid alone): buffers and steps from two fields
    combos = [["simulation.dt_s=1e-7", "simulation.duration_s=10"],
              ["simulation.dt_s=1e-6", "channel.max_delay_s=3600"],
              ["simulation.dt_s=1e-7", "channel.max_delay_s=2"],
              ["simulation.duration_s=1e7"], ["simulation.duration_s=100000"]]
    for c in combos:
        argv = ["run", BASE]
        for s in c:
            argv += ["--set", s]
        out.append(Case("--set", tuple(argv)))
    return out


def toml_cases(inputs: Path) -> list[Case]:
    d = inputs / "toml"
    d.mkdir(parents=True, exist_ok=True)
    out = []
    for name, content in TOML_CASES.items():
        p = _write(d / f"{name}.toml", content)
        for cmd in (("run", "--no-figure"), ("show",)):
            out.append(Case("TOML files", (cmd[0], str(p), *cmd[1:])))
    folder = d / "folder.toml"
    folder.mkdir(exist_ok=True)
    for target in ("/dev/zero", "/dev/urandom", str(folder), str(d / "missing.toml"), str(d / ("x" * 300)) + ".toml", str(d / "nul\x00.toml")):
        out.append(Case("TOML files", ("show", target)))
    return out


def csv_cases(inputs: Path) -> list[Case]:
    d = inputs / "csv"
    d.mkdir(parents=True, exist_ok=True)
    out = []
    for name, content in CSV_CASES.items():
        p = _write(d / f"delay-{name}.csv", content)
        for direction in ("forward", "backward"):
            table = "{kind=\"trace\",path=" + toml_value(str(p)) + "}"
            out.append(Case("CSV delay traces", ("run", BASE, "--no-figure", "--set", f"channel.{direction}.delay={table}")))
        out.append(Case("CSV delay traces", ("sweep", BASE, "--no-plots", "--set",
                                              "channel.forward.delay={kind=\"trace\",path=" + toml_value(str(p)) + "}")))
    for special in ("/dev/zero", "/dev/urandom", str(d)):  # no end to read, or not a file at all
        table = "{kind=\"trace\",path=" + toml_value(special) + "}"
        out.append(Case("CSV delay traces", ("run", BASE, "--no-figure", "--set", f"channel.forward.delay={table}")))
        table = "{kind=\"csv\",path=" + toml_value(special) + "}"
        out.append(Case("CSV references", ("run", BASE, "--no-figure", "--set", f"operator.reference={table}")))
    for name, content in REF_CASES.items():
        p = _write(d / f"ref-{name}.csv", content)
        table = "{kind=\"csv\",path=" + toml_value(str(p)) + "}"
        for cmd in (("run", "--no-figure"), ("compare", "-c", "direct")):
            out.append(Case("CSV references", (cmd[0], BASE, *cmd[1:], "--set", f"operator.reference={table}")))
    return out


def parquet_cases(inputs: Path) -> list[Case]:
    files = parquet_inputs(inputs / "parquet")
    good = files.pop("good")
    node_m, node_s = files.pop("node_master"), files.pop("node_slave")
    files["dev_zero"], files["dev_urandom"] = Path("/dev/zero"), Path("/dev/urandom")
    out = []
    for name, p in files.items():
        out.append(Case("Parquet inputs", ("live-merge", "--master", str(node_m), "--slave", str(node_s),
                                            "--proxy-log", str(p))))
        out.append(Case("Parquet inputs", ("export", str(p), "--to", "csv")))
        out.append(Case("Parquet inputs", ("compare", BASE, "-c", "direct", "--trace", str(p))))
        out.append(Case("Parquet inputs", ("live-merge", "--master", str(p), "--slave", str(good))))
        out.append(Case("Parquet inputs", ("live-merge", "--master", str(good), "--slave", str(p))))
    # ours, but not node traces
    out.append(Case("Parquet inputs", ("live-merge", "--master", str(good), "--slave", str(good))))
    return out


def out_cases(inputs: Path) -> list[Case]:
    d = inputs / "out"
    d.mkdir(parents=True, exist_ok=True)
    a_file = _write(d / "a-file", "x")
    good = inputs / "parquet" / "good.parquet"
    targets = {
        "existing file": str(a_file), "under a file": str(a_file / "sub"), "deep under a file": str(a_file / "a" / "b"),
        "NUL byte": str(d / "o\x00ut"), "name too long": str(d / ("x" * 300)),
        "path too long": str(d / "/".join(["y" * 200] * 25)),
        "read-only (proc)": "/proc/passivelink-out", "read-only (sys)": "/sys/passivelink-out",
        "broken symlink": str(d / "dangling"),
    }
    link = d / "dangling"
    if not link.is_symlink():
        link.symlink_to(d / "nowhere" / "at-all")
    if os.geteuid() != 0:  # root may write anywhere; only a normal user is stopped by the mode bits
        locked = d / "locked"
        locked.mkdir(exist_ok=True)
        locked.chmod(0o555)
        targets["no permission"] = str(locked / "o")
    out = []
    for what, target in targets.items():
        for argv in (("run", BASE, "--no-figure"), ("compare", BASE, "-c", "direct"), ("sweep", BASE, "--no-plots"),
                     ("export", str(good), "--to", "csv"),
                     ("live-merge", "--master", str(good), "--slave", str(good))):
            out.append(Case("--out paths", (*argv, "--out", target)))
    return out


def sweep_cases() -> list[Case]:
    top = cfg.SEED_MAX
    bad = [
        ["--set", f"simulation.seed={top}", "--seeds", "2"], ["--set", f"simulation.seed={top - 5}", "--seeds", "10"],
        ["--grid", f"simulation.seed={top - 1},{top}", "--seeds", "2"], ["--grid", f"simulation.seed={top + 1}"],
        ["--seeds", "1e9"], ["--seeds", "1000000000"], ["--seeds", str(10**30)], ["--seeds", "0"], ["--seeds", "-3"],
        ["--seeds", "nan"], ["--grid", "gains.k_pr_Ns_per_m=1:1000:0.0001", "--seeds", "100"],
        ["--grid", "gains.k_pr_Ns_per_m=1:1e308:1e-300"], ["--grid", "gains.k_pr_Ns_per_m=-1e308:1e308:1e-308"],
        ["--grid", "gains.k_pr_Ns_per_m=0:1:0"], ["--grid", "gains.k_pr_Ns_per_m=1:0:1"], ["--grid", "gains.k_pr_Ns_per_m=nan:1:1"],
        ["--grid", "gains.k_pr_Ns_per_m=1:inf:1"], ["--grid", "gains.k_pr_Ns_per_m=1,1"], ["--grid", "gains.k_pr_Ns_per_m="],
        ["--grid", "=1,2"], ["--grid", "gains.k_pr_Ns_per_m"], ["--grid", "gains..k=1,2"], ["--grid", "name.x=1,2"],
        ["--grid", "a+a=1,2"], ["--grid", "gains.k_pr_Ns_per_m=1,2", "--grid", "gains.k_pr_Ns_per_m=3"],
        ["--grid", "simulation.duration_s=1\n2"], ["--grid", "gains.k_pr_Ns_per_m=-1,1"],
        ["--set", "simulation.duration_s=10000", "--seeds", "20000"],
        ["--set", "simulation.duration_s=10000", "--grid", "gains.k_pr_Ns_per_m=1:100:1", "--seeds", "200"],
        ["--trace-run", "5"], ["--trace-run", "-1"], ["--trace-run", "x"], ["--trace-run", str(2**70)],
        ["--set", "simulation.duration_s=10000", "--seeds", "3", "--trace-run", "0,1,2"],
        ["--workers", "0"], ["--chunk", "0"], ["--scheduler", "nowhere"], ["--scheduler", "tcp://127.0.0.1:notaport"],
        ["-c", "pid"], ["-c", "direct,direct"], ["--workers", "-1"],
    ]
    return [Case("sweep grids", ("sweep", BASE, "--no-plots", *b)) for b in bad]


def cases(inputs: Path) -> list[Case]:
    """All generated cases (deterministic order)."""
    return (field_cases(inputs) + set_cases() + toml_cases(inputs) + csv_cases(inputs) + parquet_cases(inputs)
            + out_cases(inputs) + sweep_cases())


def sample(all_cases: list[Case], n: int, seed: int = 0) -> list[Case]:
    """About n cases, every group represented in proportion (at least 3 of each)."""
    rng = random.Random(seed)
    by: dict[str, list[Case]] = {}
    for c in all_cases:
        by.setdefault(c.group, []).append(c)
    out = []
    for group, items in by.items():
        k = max(3, round(n * len(items) / len(all_cases)))
        out += rng.sample(items, min(k, len(items)))
    return out


# --- values at the bounds (valid: they must run, or be refused cleanly by a derived check) ---------
def edge_values(spot: FieldSpot) -> list[object]:
    """The ends of a numeric field's Range (just inside an open end), as the user may type them."""
    name = spot.path.rsplit(".", 1)[-1]
    r = cfg.field_range(spot.model, name) or _range_in(spot.annotation)
    if r is None:
        return []
    vals = []
    # an open end: the nearest representable value inside (5e-324 above an open 0)
    vals.append(math.nextafter(float(r.low), INF) if r.low_open else r.low)
    vals.append(math.nextafter(float(r.high), -INF) if r.high_open else r.high)
    if r.inf_ok:
        vals.append(INF)
    return vals


EDGE_DURATION = "simulation.duration_s=0.05"


def edge_cases() -> list[Case]:
    """`run` (figure included) of BASE with one field at an end of its range, 50 ms long."""
    out = []
    for spot in field_spots():
        for v in edge_values(spot):
            sets = [f"{k}={toml_value(x)}" for k, x in spot.setup] + [f"{spot.path}={toml_value(v)}"]
            if not spot.path.startswith("simulation.duration_s"):
                sets.insert(0, EDGE_DURATION)
            argv = ["run", BASE]
            for item in sets:
                argv += ["--set", item]
            out.append(Case("values at the bounds", tuple(argv)))
    return out
