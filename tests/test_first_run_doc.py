"""README's first-run section is benchmarks/run.py's rendering of a measured run.

No test times anything; what is checked is that the section exists once between its markers,
records the numbers it was rendered from (an HTML comment), and is exactly what the script renders
from them: a hand-edited number or a stale text fails. Regenerate with
`python benchmarks/run.py --startup-only --write-readme` (about a minute; two compilations).
"""

from __future__ import annotations

import importlib.util
import json
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def _bench():
    spec = importlib.util.spec_from_file_location("bench_run", ROOT / "benchmarks" / "run.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_first_run_section_is_the_rendering_of_its_recorded_measurement():
    run = _bench()
    text = (ROOT / "README.md").read_text()
    assert text.count(run.README_BEGIN) == 1 and text.count(run.README_END) == 1
    section = run.README_BEGIN + text.split(run.README_BEGIN, 1)[1].split(run.README_END, 1)[0] + run.README_END
    found = re.search(r"<!-- measured: (\{.*?\}) -->", section)
    assert found, "run: python benchmarks/run.py --startup-only --write-readme"
    rec = json.loads(found.group(1))
    assert set(run.README_KEYS) <= set(rec) and set(run.README_AUTO_KEYS) <= set(rec)
    assert all(isinstance(rec[k], (int, float)) and rec[k] > 0 for k in run.README_KEYS + run.README_AUTO_KEYS)
    assert section == run.render_readme_text(rec)


def test_rendering_a_run_keeps_every_number_it_states():
    run = _bench()
    out = {k: 1.0 + i / 7 for i, k in enumerate(run.README_KEYS)}
    auto = dict(auto_interpret_extra_cpu_s_per_step=52e-6, auto_numba_load_cpu_s=0.61, auto_compile_cpu_s=11.3,
                auto_break_even_steps_cached=11_800.4, auto_break_even_steps_not_cached=230_001,
                auto_rule_break_even_steps_cached=9_000, auto_rule_break_even_steps_not_cached=175_000)
    out.update(auto)
    out.update(date_utc="2026-01-01 00:00 UTC", load_average_before=0.5, load_average_after=0.75, machine="m",
               startup_bytecode_cache_written=True)
    text = run.render_readme(out)
    rec = json.loads(re.search(r"<!-- measured: (\{.*?\}) -->", text).group(1))
    for k in run.README_KEYS:
        assert rec[k] == round(out[k], 2)
        assert f"{out[k]:.1f} s" in text, k
    for number in ("52 us per control step", "0.61 s", "11.3 s", "11,800 steps", "230,001 when", "9,000 and 175,000"):
        assert number in text, number
