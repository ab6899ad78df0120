"""Generate docs/scenario-format.md from the pydantic scenario models.

One source of truth: field names, types, defaults and bounds come from the models in
src/passivelink/scenario/config.py, descriptions from the comments next to each field there (and
the class docstrings), cross-field rules from the validators' error messages. Units come from the
SI suffix of each field name. `tests/test_scenarios.py` fails when the committed doc is stale or a
field has no unit or no description.

    .venv/bin/python scripts/make_scenario_doc.py          # rewrite docs/scenario-format.md
    .venv/bin/python scripts/make_scenario_doc.py --check  # exit 1 if it is stale
"""

from __future__ import annotations

import ast
import inspect
import io
import math
import sys
import tokenize
import typing
from pathlib import Path

from pydantic import BaseModel
from pydantic.fields import FieldInfo

from passivelink.scenario import config as cfg

ROOT = Path(__file__).resolve().parent.parent
DOC = ROOT / "docs" / "scenario-format.md"

# Unit of a field from its name's SI suffix (longest suffix first).
SUFFIX_UNITS = [
    ("_m2_per_s2", "m²/s²"), ("_Ns_per_m", "N s/m"), ("_N_per_m", "N/m"), ("_m_per_s", "m/s"),
    ("_per_s", "1/s"), ("_kg", "kg"), ("_hz", "Hz"), ("_rad", "rad"), ("_J", "J"), ("_W", "W"),
    ("_N", "N"), ("_s", "s"), ("_m", "m"),
]
# Fields whose name has no SI suffix: their unit, "-" if dimensionless.
NAMED_UNITS = {
    "counts_per_rev": "counts/rev", "exponent": "-", "side": "-", "probability": "-",
    "p_good_to_bad": "-", "p_bad_to_good": "-", "loss_good": "-", "loss_bad": "-", "seed": "-",
    "tdot_bound": "-", "enabled": "-", "kind": "-", "model": "-", "name": "-", "description": "-",
    "controller": "-", "path": "-", "segments": "-", "forces": "-", "walls": "-", "to_m": "m",
    "physics_substeps": "-", "rendering": "-", "virtual_wall_unilateral": "-", "tdot_estimator": "-",
    "power_pc_port": "-", "alpha_zoh_fraction": "-", "mode": "-",
    "joint": "-", "joints": "-", "force_sensor": "-", "site": "-", "driver": "-", "options": "-", "sign": "-",
    "dof": "-", "axis": "-", "normal": "-", "direction": "-", "points": "-", "obstacles": "-", "shape": "-",
}
# Descriptions for fields that have no comment in config.py (kept short; prefer adding a comment
# there). The test requires every field to have one or the other.
EXTRA = {
    ("Simulation", "duration_s"): "Simulated time; the run has round(duration/dt) steps.",
    ("Device", "mass_kg"): "Moving mass m_i of eq 22.",
    ("Scenario", "name"): "Name of the scenario (output folders are named after it).",
    ("Scenario", "description"): "One line shown by `passivelink scenarios`.",
    ("Scenario", "controller"): "Default controller: direct, wave, tdpa, r-passivity, power-pc or proposed (`--controller` overrides).",
    ("Scenario", "simulation"): "Clock, length, seed and divergence bounds.",
    ("Scenario", "master"): "Master device.",
    ("Scenario", "slave"): "Slave device.",
    ("Scenario", "operator"): "Human operator model.",
    ("Scenario", "environment"): "Remote environment (analytic walls, or a MuJoCo model).",
    ("Devices", "master"): "The master node's device (docs/devices.md).",
    ("Devices", "slave"): "The slave node's device (docs/devices.md).",
    ("DeviceDriver", "calibration"): "Device units -> SI for this axis.",
    ("Environment", "mujoco"): "The MuJoCo model of kind \"mujoco\" (docs/plants.md).",
    ("Scenario", "channel"): "Communication channel, one link per direction.",
    ("Scenario", "gains"): "Controller parameters.",
    ("Scenario", "metrics"): "Thresholds used by the metrics.",
    ("Device", "encoder"): "Position sensor (ideal unless enabled).",
    ("Encoder", "enabled"): "false: the controller reads the true position and velocity.",
    ("Sinusoid", "amplitude_m"): "Amplitude of x_ref.",
    ("Sinusoid", "frequency_hz"): "Frequency of x_ref.",
    ("Sinusoid", "offset_m"): "Centre of x_ref.",
    ("Sinusoid", "phase_rad"): "Phase at t = 0: x_ref = offset + amplitude sin(2 pi f t + phase).",
    ("Move", "duration_s"): "Length of the segment.",
    ("Move", "to_m"): "Target position; omitted = hold the current one.",
    ("Moves", "segments"): "The segments, in order; after the last one the reference holds.",
    ("CsvReference", "path"): "CSV file with header `t,x` (t increasing); relative paths are relative to the scenario file.",
    ("ForceStep", "start_s"): "Start of the window (inclusive).",
    ("ForceStep", "stop_s"): "End of the window (exclusive).",
    ("ForceStep", "force_N"): "Force added to the operator force on the master (+x).",
    ("Operator", "kind"): "hand: PD spring-damper to the reference plus scripted forces; force: scripted forces only.",
    ("Operator", "stiffness_N_per_m"): "Hand stiffness K_h.",
    ("Operator", "damping_Ns_per_m"): "Hand damping B_h.",
    ("Operator", "reference"): "Reference the hand tracks: sinusoid, moves or csv.",
    ("Operator", "forces"): "Scripted force steps (added to the hand force).",
    ("Wall", "position_m"): "Wall surface position.",
    ("Wall", "side"): "+1: the wall occupies x > position; -1: x < position.",
    ("Wall", "stiffness_N_per_m"): "Contact stiffness k (Hunt-Crossley: N/m^n).",
    ("Wall", "damping_Ns_per_m"): "Contact damping c (Hunt-Crossley: multiplies d^n).",
    ("Wall", "model"): "kelvin-voigt: k d + c d'; hunt-crossley: k d^n + c d^n d' (d = penetration); clipped at 0 (a wall only pushes).",
    ("Environment", "walls"): "Up to 4 unilateral walls; none = free space.",
    ("ConstantDelay", "value_s"): "Delay of every packet.",
    ("SinusoidalDelay", "mean_s"): "Mean delay.",
    ("SinusoidalDelay", "amplitude_s"): "Amplitude: delay = mean + amplitude sin(2 pi f t_send).",
    ("SinusoidalDelay", "frequency_hz"): "Frequency of the delay variation.",
    ("UniformDelay", "low_s"): "Smallest delay.",
    ("UniformDelay", "high_s"): "Largest delay.",
    ("NormalDelay", "mean_s"): "Mean before truncation.",
    ("NormalDelay", "std_s"): "Standard deviation before truncation.",
    ("NormalDelay", "low_s"): "Lower truncation bound.",
    ("NormalDelay", "high_s"): "Upper truncation bound.",
    ("ExponentialDelay", "shift_s"): "Smallest delay.",
    ("ExponentialDelay", "scale_s"): "Mean of the exponential part.",
    ("ExponentialDelay", "max_s"): "Truncation bound (largest delay).",
    ("TraceDelay", "path"): "CSV with column `delay_s` (>= 0) and optional `t` (increasing): without `t` one delay per packet, cycled; with `t` linear interpolation at the send time.",
    ("BernoulliLoss", "probability"): "Probability that a packet is lost, independently.",
    ("GilbertElliottLoss", "p_good_to_bad"): "Per-packet probability of going from the good to the bad state.",
    ("GilbertElliottLoss", "p_bad_to_good"): "Per-packet probability of returning to the good state (mean burst 1/p).",
    ("GilbertElliottLoss", "loss_good"): "Loss probability in the good state.",
    ("GilbertElliottLoss", "loss_bad"): "Loss probability in the bad state.",
    ("Link", "delay"): "Delay model (table with `kind`).",
    ("Link", "loss"): "Loss model (table with `kind`).",
    ("Simulation", "seed"): "Seed of every random draw of the run (channel delays and losses).",
    ("Metrics", "contact_threshold_N"): "|f_e| above this counts as contact.",
}
# `kind` of each discriminated-union member: its own value is the documentation.
KIND_DOC = "Selects this model."


def field_comments() -> dict[tuple[str, str], str]:
    """(class, field) -> the comment on its line, or the comment lines right above it."""
    src = inspect.getsource(cfg)
    comments: dict[int, str] = {}
    for tok in tokenize.generate_tokens(io.StringIO(src).readline):
        if tok.type == tokenize.COMMENT:
            comments[tok.start[0]] = tok.string.lstrip("#").strip()
    lines = src.splitlines()
    out = {}
    for node in ast.walk(ast.parse(src)):
        if not isinstance(node, ast.ClassDef):
            continue
        for stmt in node.body:
            if isinstance(stmt, ast.AnnAssign) and isinstance(stmt.target, ast.Name):
                text = comments.get(stmt.end_lineno)
                if text is None:
                    above = []
                    ln = stmt.lineno - 1
                    while ln >= 1 and lines[ln - 1].strip().startswith("#") and ln in comments:
                        above.insert(0, comments[ln])
                        ln -= 1
                    text = " ".join(above) if above else None
                if text:
                    out[(node.name, stmt.target.id)] = text
    return out


def validator_rules(model: type[BaseModel]) -> list[str]:
    """Messages of the ValueErrors a model's validators raise (its cross-field rules)."""
    try:
        tree = ast.parse(inspect.getsource(model).strip())
    except (OSError, TypeError):
        return []
    rules = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Raise) and isinstance(node.exc, ast.Call) and node.exc.args:
            arg = node.exc.args[0]
            if isinstance(arg, ast.Constant) and isinstance(arg.value, str):
                rules.append(arg.value)
        # the shared ordering rule, config._ordered(self, "low", "high")
        if (isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id == "_ordered"
                and len(node.args) == 3 and all(isinstance(a, ast.Constant) for a in node.args[1:])):
            rules.append(f"{node.args[2].value} must be >= {node.args[1].value}")
    return rules


def unit_of(name: str, annotation=None) -> str | None:
    if annotation is not None and _models_in(annotation) and typing.get_origin(_strip(annotation)) is not list:
        return "-"  # a table (or a `kind` union of tables): its fields carry the units
    if name in NAMED_UNITS:
        return NAMED_UNITS[name]
    for suffix, unit in SUFFIX_UNITS:
        if name.endswith(suffix):
            return unit
    return None


def _models_in(tp) -> list[type[BaseModel]]:
    if isinstance(tp, type) and issubclass(tp, BaseModel):
        return [tp]
    out = []
    for a in typing.get_args(tp):
        out += _models_in(a)
    return out


def type_text(tp) -> str:
    origin = typing.get_origin(tp)
    if origin is typing.Annotated:
        return type_text(typing.get_args(tp)[0])
    if origin is typing.Literal:
        return " \\| ".join(f"`{v!r}`".replace("'", '"') for v in typing.get_args(tp))
    if origin in (typing.Union, getattr(__import__("types"), "UnionType", None)):
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        models = _models_in(tp)
        if models and len(models) == len(args):
            kinds = [m.model_fields["kind"].default for m in models if "kind" in m.model_fields]
            return "table, `kind` = " + " \\| ".join(f'`"{k}"`' for k in kinds)
        txt = " \\| ".join(type_text(a) for a in args)
        return txt + (" (optional)" if type(None) in typing.get_args(tp) else "")
    if origin is list:
        (arg,) = typing.get_args(tp)
        inner = _models_in(arg)
        return f"array of tables ({inner[0].__name__})" if inner else f"array of {type_text(arg)}"
    if isinstance(tp, type) and issubclass(tp, BaseModel):
        return f"table ({tp.__name__})"
    return {float: "float", int: "integer", bool: "boolean", str: "string", Path: "path"}.get(tp, str(tp))


def bounds_text(info: FieldInfo) -> str:
    parts = []
    for m in info.metadata:
        if isinstance(m, cfg.Range):  # config.bounded: the range its errors state
            parts.append(m.text())
            continue
        for attr, sym in (("gt", ">"), ("ge", ">="), ("lt", "<"), ("le", "<="), ("min_length", "length >="),
                          ("max_length", "length <=")):
            v = getattr(m, attr, None)
            if v is not None:
                parts.append(f"{sym} {v:g}" if isinstance(v, (int, float)) else f"{sym} {v}")
    return ", ".join(parts)


def default_text(info: FieldInfo) -> str:
    if info.is_required():
        return "required"
    d = info.default
    if isinstance(d, BaseModel):
        return "(table defaults)"
    if isinstance(d, bool):
        return f"`{str(d).lower()}`"
    if isinstance(d, float):
        return "`inf`" if math.isinf(d) else f"`{d:g}`"
    if d is None:
        return "omitted"
    if isinstance(d, str):
        return f'`"{d}"`'
    if isinstance(d, list):
        return "`[]`" if not d else f"`{d}`"
    return f"`{d}`"


def collect(model, path, seen, order):
    """Walk the model tree from Scenario: order of first appearance, every dotted path used."""
    if model not in seen:
        seen[model] = []
        order.append(model)
    seen[model].append(path)
    for name, info in model.model_fields.items():
        for sub in _models_in(info.annotation):
            is_list = typing.get_origin(_strip(info.annotation)) is list
            sub_path = f"{path}.{name}" if path else name
            collect(sub, f"{sub_path}[]" if is_list else sub_path, seen, order)


def _strip(tp):
    while typing.get_origin(tp) is typing.Annotated:
        tp = typing.get_args(tp)[0]
    return tp


def rows_of(model, comments):
    """(field, type, unit, default, bounds, description) of each field of a model."""
    rows = []
    for name, info in model.model_fields.items():
        desc = comments.get((model.__name__, name)) or EXTRA.get((model.__name__, name))
        if name == "kind" and typing.get_origin(_strip(info.annotation)) is typing.Literal and desc is None:
            desc = KIND_DOC
        rows.append((name, type_text(info.annotation), unit_of(name, info.annotation), default_text(info),
                     bounds_text(info), desc))
    return rows


def undocumented() -> list[str]:
    """Fields without a unit or without a description (the test requires none)."""
    seen, order = {}, []
    collect(cfg.Scenario, "", seen, order)
    comments = field_comments()
    bad = []
    for model in order:
        for name, _, unit, _, _, desc in rows_of(model, comments):
            if unit is None or not desc:
                bad.append(f"{model.__name__}.{name}: " + ("no unit" if unit is None else "no description"))
    return bad


HEADER = """\
# Scenario format

<!-- Generated by scripts/make_scenario_doc.py from src/passivelink/scenario/config.py. Do not
edit by hand: edit the models (comments next to each field) and rerun the script;
tests/test_scenarios.py fails when this file is stale. -->

A scenario is a TOML file (or a built-in name) holding everything a run needs, its random seed
included: the same scenario gives the same trace, bit for bit. All quantities are SI; the unit is
in the field name (`_s` seconds, `_m` metres, `_kg`, `_N`, `_N_per_m`, `_Ns_per_m`, `_hz`, ...).
Every field has a default, so a file only lists what differs; unknown keys are errors.

```bash
passivelink show wall-contact > my.toml        # the fully resolved scenario: a valid file
passivelink run my.toml -c tdpa --out out/my   # run a file ...
passivelink run wall-contact --set environment.walls.0.stiffness_N_per_m=5000 \\
    --set channel.forward.delay.value_s=0.2     # ... or override fields of a built-in
passivelink show free-motion | passivelink run /dev/stdin --json   # a pipe works too
```

`--set dotted.key=value` takes a TOML value (number, boolean, `"string"`, `[array]`,
`{inline = "table"}`; anything else is a string); integers in the key index arrays of tables
(`environment.walls.0.stiffness_N_per_m`; index = length appends a table). Overrides apply in
order. Relative `path` fields in a scenario file are relative to that file.

From Python the same overrides, validated the same way, are `Scenario.with_`:

```python
import passivelink as pl

sc = pl.scenario("wall-contact")                                   # a built-in name or a TOML path
sc.with_(channel__forward__delay__value_s=0.2).channel.forward.delay.value_s   # 0.2
sc.with_({"environment.walls.0.stiffness_N_per_m": 5000.0}).environment.walls[0].stiffness_N_per_m   # 5000.0
```

(`__` stands for `.` in keyword arguments; a dict takes the dotted keys as they are.) A bad value
raises `ScenarioError`, a `ValueError` with the one-line message the CLI prints;
`sc.model_copy(update=...)`, pydantic's copy, does not validate.

A minimal file (everything else at its default):

```toml
name = "my-wall"
controller = "tdpa"

[simulation]
duration_s = 5.0

[[environment.walls]]
position_m = 0.008
stiffness_N_per_m = 10000.0

[channel.forward]
delay = { kind = "uniform", low_s = 0.05, high_s = 0.15 }
loss = { kind = "bernoulli", probability = 0.05 }

[channel.backward]
delay = { kind = "constant", value_s = 0.1 }
```

Bad input is reported as one line naming the field and what is allowed, with exit code 2 and
nothing written, e.g.

```
$ passivelink run free-motion --set slave.mass_kg=-0.01
error: scenario field 'slave.mass_kg': must be in [1e-09, 1e+06] kg (got -0.01)
```

Every number has a range (the **allowed** column; `[` `]` include the end, `(` `)` exclude it, "or
inf" admits `inf` as "no limit"), wide enough for any physical rig and narrow enough that no
accepted value overflows a float product or sizes an absurd allocation. Numbers must be TOML
numbers (`true` or `"0.5"` is refused), flags `true`/`false`. Sizes derived from several fields are
checked before anything is allocated: the run's steps (`duration_s / dt_s`, at most
@MAX_STEPS@; the error states the memory such a run would need, from the measured
`scenario/config.run_memory_bytes`), and the channel's buffers (`max_delay_s / dt_s`, at most
@MAX_RING@ packets per direction). A scenario `name` is a folder of `out/`: 1 to @NAME_MAX@
printable characters, no `/` or `\\`, not `.` or `..`.

Columns below: **unit** (`-` = dimensionless or a table), **default**, **allowed** (bounds; a
`kind` table selects one model of a union). `x[]` is an array of tables (`[[x]]` in TOML).
"""


def render() -> str:
    seen, order = {}, []
    collect(cfg.Scenario, "", seen, order)
    comments = field_comments()
    out = [HEADER.replace("@MAX_STEPS@", f"{cfg.MAX_STEPS:,}").replace("@MAX_RING@", f"{cfg.MAX_RING:,}")
           .replace("@NAME_MAX@", str(cfg.NAME_MAX))]
    for model in order:
        paths = ", ".join(f"`{p}`" if p else "top level" for p in dict.fromkeys(seen[model]))
        out.append(f"\n## {model.__name__} ({paths})\n")
        doc = inspect.getdoc(model)
        if doc and model is not cfg.Scenario and not doc.startswith("!!!"):
            out.append(" ".join(doc.split()) + "\n")
        elif model is cfg.Scenario:
            out.append("A complete, reproducible teleoperation experiment.\n")
        rules = validator_rules(model)
        if rules:
            out.append("Rule: " + "; ".join(rules) + ".\n")
        out.append("\n| field | type | unit | default | allowed | meaning |\n|---|---|---|---|---|---|\n")
        for name, tp, unit, default, bounds, desc in rows_of(model, comments):
            desc = (desc or "?").replace("|", "\\|")
            out.append(f"| `{name}` | {tp} | {unit or '?'} | {default} | {bounds} | {desc} |\n")
    return "".join(out)


def main(argv):
    text = render()
    if "--check" in argv:
        if not DOC.exists() or DOC.read_text() != text:
            print(f"{DOC.relative_to(ROOT)} is stale: run scripts/make_scenario_doc.py", file=sys.stderr)
            return 1
        return 0
    missing = undocumented()
    if missing:
        print("fields without unit/description:\n  " + "\n  ".join(missing), file=sys.stderr)
    DOC.parent.mkdir(parents=True, exist_ok=True)
    DOC.write_text(text)
    print(f"wrote {DOC.relative_to(ROOT)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
