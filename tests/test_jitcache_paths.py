"""Numba's on-disk cache does not depend on where the package is (core/jitcache.PackageCacheLocator).

Two copies of the package at different paths, one cache directory: machine code compiled from the
first copy is loaded by the second (no compile), and `is_cached` agrees with what Numba does.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import passivelink
from passivelink.channel.schedule import held_sequence
from passivelink.core import jitcache

pytest.importorskip("numba")

PKG = Path(passivelink.__file__).resolve().parent

PROBE = """
import json, numpy as np
from passivelink.core import jitcache
from passivelink.channel import schedule
cached_before = jitcache.is_cached(schedule.fill_held)
f = schedule.fill_held_jit()
out = np.empty(4, dtype=np.int64)
f(np.array([0.0, 0.002, np.nan, 0.0]), 0.001, 8, out)
print(json.dumps({"before": cached_before, "hits": sum(f.stats.cache_hits.values()),
                  "misses": sum(f.stats.cache_misses.values()), "out": out.tolist(),
                  "file": schedule.__file__, "hash": jitcache.source_hash()}))
"""


def _probe(root: Path, cache: Path) -> dict:
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    env.update(PYTHONPATH=str(root), XDG_CACHE_HOME=str(cache), PYTHONWARNINGS="ignore")
    proc = subprocess.run([sys.executable, "-c", PROBE], env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout.strip().splitlines()[-1])


def test_a_copy_at_another_path_loads_the_first_copys_machine_code(tmp_path):
    roots = [tmp_path / "first" / "site", tmp_path / "second" / "elsewhere"]
    for root in roots:
        shutil.copytree(PKG, root / "passivelink", ignore=shutil.ignore_patterns("__pycache__"))
    cache = tmp_path / "cache"
    a = _probe(roots[0], cache)
    b = _probe(roots[1], cache)
    assert a["file"].startswith(str(roots[0])) and b["file"].startswith(str(roots[1]))
    assert a["hash"] == b["hash"] == jitcache.source_hash()
    assert (a["before"], a["misses"], a["hits"]) == (False, 1, 0)  # compiled at the first path
    assert (b["before"], b["misses"], b["hits"]) == (True, 0, 1)  # loaded at the second
    expected = held_sequence(np.array([0.0, 0.002, np.nan, 0.0]), 0.001, 8, compiled=False).tolist()
    assert a["out"] == b["out"] == expected
    # filed by the package-relative folder, not by a hash of the absolute path
    assert [p.name for p in (cache / "passivelink" / "numba" / a["hash"]).iterdir()] == ["passivelink_channel"]


def test_files_outside_the_package_keep_numbas_own_layout(tmp_path):
    assert jitcache.package_subpath(str(PKG / "engine" / "batch.py")) == "passivelink_engine"
    assert jitcache.package_subpath(str(PKG / "controllers" / "base.py")) == "passivelink_controllers"
    assert jitcache.package_subpath(str(tmp_path / "user_code.py")) is None


def test_the_closure_key_ignores_the_root_path_and_nothing_else():
    from numba.core.serialize import dumps

    def key(root, payload=b"x" * 200_000):  # > 64 kB: several protocol-4 frames
        return jitcache.path_free_hash(dumps((root + "/passivelink/engine/loop.py", 3, payload)), root)

    assert key("/a") == key("/somewhere/much/longer/site-packages")
    assert key("/a") != key("/a", payload=b"y" * 200_000)  # any other content changes it
    assert key("/a") != jitcache.path_free_hash(dumps(("/a/passivelink/engine/other.py", 3, b"x" * 200_000)), "/a")
