"""`run`'s figure drawn by a forked child process, on the machine's other core.

Drawing the figure costs `run` about as much CPU as everything else it does (importing matplotlib
~0.3 s, drawing and encoding the PNG ~0.35 s on the reference machine), and none of it is needed
before the trace exists. So `run` forks a child once its inputs are validated: the child imports
matplotlib while the parent simulates, then draws the trace the parent hands it, into the same
staging folder. The wall time of `run` with its figure becomes roughly its time without plus the
drawing; the CPU time is the same as drawing in-process (a little more: the fork, the pickled
trace). The figure is the same file either way (analysis.plots.run_figure draws it in both;
tests/test_figure_worker.py compares the bytes).

Robust first: the child is a helper, never a second source of truth. Where fork is not the
platform's safe default (only Linux forks here), where PASSIVELINK_FIGURE_PROCESS=0, or whenever
the child fails for any reason (an exception, killed, no answer), the parent draws the figure
itself, exactly as without the worker, so an error is raised in the parent as it always was. The
child never outlives the command: close() ends and reaps it on every path (error, interrupt).

Protocol: the trace goes as a pickle into an anonymous temporary file opened before the fork (a
pipe would block the parent once its buffer is full while the child is still importing); the
request pipe carries only its length; the answer pipe carries b"ok" or the child's error text.
"""

from __future__ import annotations

import os
import pickle
import struct
import sys
import tempfile
import types
from pathlib import Path

ENV = "PASSIVELINK_FIGURE_PROCESS"  # "0": draw in the parent, serially
_HEADER = struct.Struct("<Q")  # the pickle's length, in bytes
ANSWER_TIMEOUT_S = 300.0


def _read_exactly(fd: int, n: int) -> bytes:
    """n bytes from fd, or fewer if it reaches end of file."""
    chunks, got = [], 0
    while got < n:
        b = os.read(fd, n - got)
        if not b:
            break
        chunks.append(b)
        got += len(b)
    return b"".join(chunks)


class _ScenarioNames:
    """What run_figure reads of a 1-DOF run's scenario (its name; simulation.dof)."""

    def __init__(self, name: str, dof: int):
        self.name = name
        self.simulation = types.SimpleNamespace(dof=dof)


class _TraceView:
    """What run_figure reads of a 1-DOF trace: its columns by name, t, controller, diverged and
    the scenario's name. Sent instead of the Trace so that the child need not import the pydantic
    scenario models (~0.1 s) to unpickle one: it forks before they are loaded, and imports
    matplotlib meanwhile. (Should run_figure read more, the child fails and the parent draws.)"""

    def __init__(self, array, columns, controller: str, diverged: bool, scenario_name: str):
        self.array, self.columns, self.controller, self.diverged = array, tuple(columns), controller, diverged
        self.scenario = _ScenarioNames(scenario_name, 1)

    def __getitem__(self, name: str):
        return self.array[:, self.columns.index(name)]

    @property
    def t(self):
        return self["t"]


def _sendable(trace):
    """The trace as the child gets it: a _TraceView of a 1-DOF run; an n-DOF run's figure reads
    more of the scenario (walls, directions), so its whole Trace (the child imports the models)."""
    if trace.scenario.simulation.dof == 1:
        return _TraceView(trace.array, trace.columns, trace.controller, trace.diverged, trace.scenario.name)
    return trace


def _draw(trace, path, style) -> None:
    from ..analysis.plots import run_figure  # lazy: matplotlib

    run_figure(trace, path, style=style)


def _child(req_r: int, res_w: int, data_fd: int) -> int:
    """The child's life: import what drawing needs, wait for the trace, draw, answer."""
    try:
        # the imports the figure needs (analysis.plots imports matplotlib lazily, per figure)
        import matplotlib.figure  # noqa: F401
        from matplotlib.backends import backend_agg  # noqa: F401

        from ..analysis import plots  # noqa: F401

        head = _read_exactly(req_r, _HEADER.size)
        if len(head) < _HEADER.size:  # the parent closed the pipe: no figure wanted after all
            return 0
        (n,) = _HEADER.unpack(head)
        blob = os.pread(data_fd, n, 0)
        trace, path, style = pickle.loads(blob)
        _draw(trace, path, style)
        os.write(res_w, b"ok")
        return 0
    except BaseException as exc:  # noqa: BLE001 -- reported to the parent, which draws itself
        try:
            os.write(res_w, f"error: {type(exc).__name__}: {exc}".encode()[:4000])
        except OSError:
            pass
        return 1


class FigureWorker:
    """start() -> a worker (or None: draw in-process); draw(trace, path, style) hands it the trace;
    finish() waits for the file (drawing it in the parent if the child did not); close() always."""

    def __init__(self, pid: int, req_w: int, res_r: int, data):
        self.pid, self.req_w, self.res_r, self.data = pid, req_w, res_r, data
        self.request = None  # (trace, path, style) once handed over
        self.child_error: str | None = None  # why the parent drew the figure itself, if it did

    @classmethod
    def start(cls) -> "FigureWorker | None":
        import threading

        # only a single-threaded Python process forks (the CLI's own, not a test runner's or an
        # application's that called main()): a lock held by another thread would never be released
        # in the child
        if os.environ.get(ENV, "1") == "0" or not sys.platform.startswith("linux") or not hasattr(os, "fork") \
                or threading.active_count() > 1:
            return None
        data = tempfile.TemporaryFile()
        req_r, req_w = os.pipe()
        res_r, res_w = os.pipe()
        sys.stdout.flush()  # buffered output must not be written twice (by the child too)
        sys.stderr.flush()
        try:
            pid = os.fork()
        except OSError:
            for fd in (req_r, req_w, res_r, res_w):
                os.close(fd)
            data.close()
            return None
        if pid == 0:  # the child: never returns into the CLI
            code = 1
            try:
                os.close(req_w)
                os.close(res_r)
                code = _child(req_r, res_w, data.fileno())
            finally:
                os._exit(code)
        os.close(req_r)
        os.close(res_w)
        return cls(pid, req_w, res_r, data)

    def draw(self, trace, path: Path, style: str | None) -> None:
        """Hand the child the trace to draw into `path` (returns at once)."""
        self.request = (trace, path, style)
        blob = pickle.dumps((_sendable(trace), path, style), protocol=pickle.HIGHEST_PROTOCOL)
        try:
            os.pwrite(self.data.fileno(), blob, 0)
            os.write(self.req_w, _HEADER.pack(len(blob)))
        except OSError as exc:  # the child is gone (EPIPE): finish() draws in the parent
            self.child_error = f"cannot reach the figure process ({exc})"

    def finish(self) -> None:
        """Wait until the figure file is written: by the child, or else by the parent now."""
        import select

        answer = b""
        if self.child_error is None:
            # a generous bound: drawing takes ~0.4 s CPU; a child that hangs is ended, then drawn here
            if select.select([self.res_r], [], [], ANSWER_TIMEOUT_S)[0]:
                answer = _read_exactly(self.res_r, 4096)
            else:
                self.child_error = f"no answer from the figure process in {ANSWER_TIMEOUT_S:g} s"
                self.close()
        self._reap()
        if answer != b"ok" or not Path(self.request[1]).is_file():
            self.child_error = self.child_error or (answer.decode(errors="replace") or "the figure process ended")
            _draw(*self.request)

    def _reap(self) -> None:
        if self.req_w < 0:
            return
        for fd in (self.req_w, self.res_r):
            try:
                os.close(fd)
            except OSError:
                pass
        self.req_w = self.res_r = -1
        if self.pid:
            os.waitpid(self.pid, 0)
            self.pid = 0
        self.data.close()

    def close(self) -> None:
        """End the child if it is still there (the command failed or was interrupted before the
        figure) and reap it; a no-op after finish()."""
        if not self.pid:
            return
        import signal

        try:
            os.kill(self.pid, signal.SIGKILL)  # it holds nothing the parent needs; its file is staged
        except ProcessLookupError:
            pass
        self._reap()
