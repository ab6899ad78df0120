"""Traces: the interface between running and judging (DESIGN.md)."""

from .trace import Trace, read_trace  # noqa: F401
