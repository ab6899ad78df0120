"""`passivelink export TRACE --to mcap`: read back with the `mcap` reader and the ROS 2 decoder, every
message decodes and every value equals the trace's, bit for bit (NaN where the trace has NaN); the
scenario is attached; the shipped message definitions match the signal groups."""

import json
import re

import numpy as np
import pytest

mcap_reader = pytest.importorskip("mcap.reader", reason="optional extra 'mcap' not installed")
ros2_decoder = pytest.importorskip("mcap_ros2.decoder", reason="optional extra 'mcap' not installed")

from passivelink.core.layout import TRACE  # noqa: E402
from passivelink.scenario.loader import from_toml, to_toml  # noqa: E402
from passivelink.trace.signal_groups import EXTRA, SIGNAL_GROUPS, field_name, msg_text  # noqa: E402
from passivelink.trace.trace import read_trace  # noqa: E402
from test_cli import cli  # noqa: E402

SHORT = ["--set", "simulation.duration_s=0.4"]


def _run(tmp_path, capsys, controller):
    out = tmp_path / controller
    assert cli(["run", "random-delay-loss", "-c", controller, *SHORT, "--out", out, "--no-figure"], capsys)[0] == 0
    return out


def _decode(path):
    per_topic, schemas = {}, {}
    with open(path, "rb") as f:
        reader = mcap_reader.make_reader(f, decoder_factories=[ros2_decoder.DecoderFactory()])
        summary = reader.get_summary()
        meta = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
        attachments = {a.name: (a.media_type, a.data) for a in reader.iter_attachments()}
        for schema, channel, message, decoded in reader.iter_decoded_messages():
            schemas[channel.topic] = (schema.name, schema.encoding, channel.message_encoding)
            per_topic.setdefault(channel.topic, []).append((message.log_time, decoded))
    return per_topic, schemas, meta, attachments, summary


@pytest.mark.parametrize("controller", ["proposed", "direct"])
def test_mcap_round_trip_equals_the_trace(controller, tmp_path, capsys):
    run_dir = _run(tmp_path, capsys, controller)
    code, out, err = cli(["export", run_dir, "--to", "mcap"], capsys)  # a run folder as TRACE
    assert code == 0 and f"wrote {run_dir / 'trace.mcap'}" in out
    tr = read_trace(run_dir / "trace.parquet")
    per_topic, schemas, meta, attachments, _ = _decode(run_dir / "trace.mcap")
    assert set(per_topic) == {g.topic for g in SIGNAL_GROUPS}  # no extra columns in a standard trace
    n = len(tr.t)
    for g in SIGNAL_GROUPS:
        assert schemas[g.topic] == (g.msg, "ros2msg", "cdr")
        msgs = per_topic[g.topic]
        assert len(msgs) == n
        log_s = np.array([lt for lt, _ in msgs]) / 1e9
        stamps = np.array([d.header.stamp.sec + d.header.stamp.nanosec * 1e-9 for _, d in msgs])
        np.testing.assert_allclose(log_s, tr.t, atol=1e-9)  # ns resolution
        np.testing.assert_allclose(stamps, tr.t, atol=1e-9)
        for c in g.columns:
            got = np.array([getattr(d, field_name(c)) for _, d in msgs])
            assert np.array_equal(got, tr[c], equal_nan=True), (g.topic, c)
    if controller == "direct":
        assert np.isnan(tr["E_m"]).all()  # the NaN case was exercised
    media, toml = attachments["scenario.toml"]
    assert media == "application/toml" and toml.decode() == to_toml(tr.scenario)
    assert from_toml(toml.decode()) == tr.scenario
    md = meta["passivelink"]
    assert md["controller"] == controller and md["source"] == "simulation"
    assert json.loads(md["units"])["f_fb"] == "N" and json.loads(md["units"])["beta"] == "m/(N s)"


def test_a_trace_file_exports_to_another_folder_and_the_reader_helper_agrees(tmp_path, capsys):
    from passivelink.trace.mcap_export import read_mcap

    run_dir = _run(tmp_path, capsys, "tdpa")
    assert cli(["export", run_dir / "trace.parquet", "--to", "mcap,csv", "--out", tmp_path / "x"], capsys)[0] == 0
    cols, meta, att = read_mcap(tmp_path / "x" / "trace.mcap")
    tr = read_trace(run_dir / "trace.parquet")
    for c in tr.columns[1:]:
        assert np.array_equal(cols[c], tr[c], equal_nan=True), c
    assert (tmp_path / "x" / "trace.csv").exists()


def test_extra_columns_go_to_the_named_values_topic(tmp_path, capsys):
    from passivelink.trace.mcap_export import read_mcap, write_mcap

    tr = read_trace(_run(tmp_path, capsys, "proposed") / "trace.parquet")
    tr.array = np.column_stack([tr.array, np.arange(len(tr.t), dtype=float)])
    tr.columns = tr.columns + ("my_signal",)
    p = write_mcap(tr, tmp_path / "x.mcap")
    per_topic = _decode(p)[0]
    assert [d.names for _, d in per_topic[EXTRA.topic]][0] == ["my_signal"]
    assert np.array_equal(read_mcap(p)[0]["my_signal"], np.arange(len(tr.t)))


def test_the_shipped_message_definitions_match_the_signal_groups():
    grouped = [c for g in SIGNAL_GROUPS for c in g.columns]
    assert len(grouped) == len(set(grouped)) and set(grouped) | {"t"} == set(TRACE.flat_names())
    for g in SIGNAL_GROUPS:
        fields = re.findall(r"^float64 (\w+)\s+# \[([^\]]+)\]", msg_text(g.msg.rsplit("/", 1)[1]), re.M)
        assert [f for f, _ in fields] == list(g.fields)
        assert [u for _, u in fields] == [TRACE.field(c).unit or "-" for c in g.columns]
        for f in g.fields:  # ROS 2 field-name rule
            assert re.fullmatch(r"[a-z][a-z0-9_]*", f) and "__" not in f and not f.endswith("_")


def test_export_errors_are_one_line(tmp_path, capsys, monkeypatch):
    (tmp_path / "empty").mkdir()
    code, _, err = cli(["export", tmp_path / "empty", "--to", "mcap"], capsys)
    assert code == 2 and "trace.parquet" in err and err.count("\n") == 1
    import importlib.util

    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: None if name.startswith("mcap") else real(name, *a))
    code, _, err = cli(["export", tmp_path / "empty", "--to", "mcap"], capsys)
    assert code == 2 and "passivelink[mcap]" in err and err.count("\n") == 1
