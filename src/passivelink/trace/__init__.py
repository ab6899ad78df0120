"""Traces: the interface between running and judging (docs/trace.md)."""

from .trace import Trace, read_trace  # noqa: F401
