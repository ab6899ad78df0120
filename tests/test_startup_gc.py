"""The CLI raises the collector's first threshold while a command runs (cli/common.CLI_GC_THRESHOLD,
a start-up cost) and gives the caller its thresholds back: main() called in-process changes nothing."""

import gc

import pytest

from passivelink.cli import common
from passivelink.cli.main import main


def test_main_gives_the_collector_its_thresholds_back():
    before = gc.get_threshold()
    try:
        gc.set_threshold(321, 9, 8)
        with pytest.raises(SystemExit) as exc:
            main(["--version"])
        assert exc.value.code in (0, None)
        assert gc.get_threshold() == (321, 9, 8)
    finally:
        gc.set_threshold(*before)


def test_the_threshold_is_raised_never_lowered():
    before = gc.get_threshold()
    try:
        gc.set_threshold(10 * common.CLI_GC_THRESHOLD, 9, 8)
        assert common.raise_gc_threshold() == (10 * common.CLI_GC_THRESHOLD, 9, 8)
        assert gc.get_threshold() == (10 * common.CLI_GC_THRESHOLD, 9, 8)
        gc.set_threshold(700, 9, 8)
        assert common.raise_gc_threshold() == (700, 9, 8)
        assert gc.get_threshold() == (common.CLI_GC_THRESHOLD, 9, 8)
    finally:
        gc.set_threshold(*before)
