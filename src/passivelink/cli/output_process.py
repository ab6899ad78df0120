"""`run`'s figure drawn by a forked child process, on the machine's other core.

Drawing the figure costs `run` about as much CPU as everything else it does (importing matplotlib
~0.3 s, drawing and encoding the PNG ~0.35 s), and none of it is needed before the trace exists.
So `run` forks a child first thing (cli/main.py forks it before Typer parses): the child imports
NumPy and matplotlib while the parent parses, loads the scenario and simulates, then draws the
trace the parent hands it into the same staging folder, while the parent computes the metrics and
writes the trace file. The wall time of `run` comes down; its CPU time does not (a little more: the
fork, the pickled trace). The figure is the same file either way (analysis.plots.run_figure draws
it in both; tests/test_output_process.py compares the bytes). Without a figure nothing is forked:
a child writing the trace file instead (pyarrow, ~0.06 s) cost more wall time than it saved.

Robust first: the child is a helper, never a second source of truth. Where fork is not safe (only
Linux, only a process with one Python thread forks here), where PASSIVELINK_OUTPUT_PROCESS=0, or
whenever the child fails for any reason (an exception, killed, no answer), the parent draws the
figure itself, exactly as without the child, so an error is raised in the parent as it always was.
The child never outlives the command: close() ends and reaps it on every path (error, interrupt).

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

ENV = "PASSIVELINK_OUTPUT_PROCESS"  # "0": every output made in the parent, one after the other
JOBS = ("figure",)
_HEADER = struct.Struct("<Q")  # the pickle's length, in bytes
ANSWER_TIMEOUT_S = 300.0  # a child that hangs is ended after this, and the parent does its job
# a longer trace is not copied to the child (the pickle would double its memory, through a temporary
# file): its output is made in the parent, whose simulation took far longer than the saving anyway
MAX_HANDED_BYTES = 64 * 2**20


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
    the scenario's name. Sent instead of the Trace so that the figure's child need not import the
    pydantic scenario models (~0.1 s) to unpickle one: it forks before they are loaded and imports
    matplotlib meanwhile. (Should run_figure read more, the child fails and the parent draws.)"""

    def __init__(self, array, columns, controller: str, diverged: bool, scenario_name: str):
        self.array, self.columns, self.controller, self.diverged = array, tuple(columns), controller, diverged
        self.scenario = _ScenarioNames(scenario_name, 1)

    def __getitem__(self, name: str):
        return self.array[:, self.columns.index(name)]

    @property
    def t(self):
        return self["t"]


def _sendable(job: str, trace):
    """The trace as the child gets it: a _TraceView of a 1-DOF run, so that the child need not
    import the pydantic scenario models (~0.1 s) to unpickle a Trace; an n-DOF figure reads more of
    the scenario (walls, directions), so its whole Trace."""
    if trace.scenario.simulation.dof == 1:
        return _TraceView(trace.array, trace.columns, trace.controller, trace.diverged, trace.scenario.name)
    return trace


def _prepare(job: str) -> None:
    """The child's imports for its job, made while the parent loads and simulates: analysis.plots
    imports matplotlib's figure and canvas per figure; here, now."""
    os.environ["MPLBACKEND"] = "Agg"  # as cli/common.run_cli sets it (the child forks before)
    import matplotlib.figure  # noqa: F401
    from matplotlib.backends import backend_agg  # noqa: F401

    from ..analysis import plots  # noqa: F401


def make(job: str, trace, path: Path, style: str | None) -> None:
    """Make output `job` of `trace` at `path`: what the child does, and the parent without one."""
    from ..analysis.plots import run_figure  # lazy: matplotlib

    run_figure(trace, path, style=style)


def _child(job: str, req_r: int, res_w: int, data_fd: int) -> int:
    """The child's life: import what the job needs, wait for the trace, make the output, answer."""
    try:
        _prepare(job)
        head = _read_exactly(req_r, _HEADER.size)
        if len(head) < _HEADER.size:  # the parent closed the pipe: the output is not wanted after all
            return 0
        (n,) = _HEADER.unpack(head)
        trace, path, style = pickle.loads(os.pread(data_fd, n, 0))
        make(job, trace, path, style)
        os.write(res_w, b"ok")
        return 0
    except BaseException as exc:  # noqa: BLE001 -- reported to the parent, which makes the output itself
        try:
            os.write(res_w, f"error: {type(exc).__name__}: {exc}".encode()[:4000])
        except OSError:
            pass
        return 1


class OutputProcess:
    """start(job) -> a child for `job` (or None: make it in-process); hand(trace, path, style) gives
    it the trace; finish() waits for the file (made by the parent if the child did not); close()
    always, on every path."""

    def __init__(self, job: str, pid: int, req_w: int, res_r: int, data):
        self.job, self.pid, self.req_w, self.res_r, self.data = job, pid, req_w, res_r, data
        self.request = None  # (trace, path, style) once handed over
        self.child_error: str | None = None  # why the parent made the output itself, if it did

    @classmethod
    def start(cls, job: str) -> "OutputProcess | None":
        import threading

        if job not in JOBS:
            raise ValueError(f"job {job!r} is unknown; allowed: {', '.join(JOBS)}")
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
                code = _child(job, req_r, res_w, data.fileno())
            finally:
                os._exit(code)
        os.close(req_r)
        os.close(res_w)
        return cls(job, pid, req_w, res_r, data)

    def hand(self, trace, path: Path, style: str | None = None) -> None:
        """Give the child the trace to make its output at `path` from (returns at once)."""
        self.request = (trace, path, style)
        if trace.array.nbytes > MAX_HANDED_BYTES:
            self.child_error = f"a trace of {trace.array.nbytes / 2**20:.0f} MB is made here, not copied"
            self.close()
            return
        blob = pickle.dumps((_sendable(self.job, trace), path, style), protocol=pickle.HIGHEST_PROTOCOL)
        try:
            os.pwrite(self.data.fileno(), blob, 0)
            os.write(self.req_w, _HEADER.pack(len(blob)))
        except OSError as exc:  # the child is gone (EPIPE): finish() makes the output in the parent
            self.child_error = f"cannot reach the output process ({exc})"

    def finish(self) -> None:
        """Wait until the output file is written: by the child, or else by the parent now."""
        import select

        answer = b""
        if self.child_error is None:
            if select.select([self.res_r], [], [], ANSWER_TIMEOUT_S)[0]:
                answer = _read_exactly(self.res_r, 4096)
            else:
                self.child_error = f"no answer from the output process in {ANSWER_TIMEOUT_S:g} s"
                self.close()
        self._reap()
        path = Path(self.request[1])
        if answer != b"ok" or not path.is_file():
            self.child_error = self.child_error or (answer.decode(errors="replace") or "the output process ended")
            for stray in path.parent.glob(f".{path.name}.*"):  # a child ended inside core/io.atomic_write
                stray.unlink(missing_ok=True)
            make(self.job, *self.request)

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
        output) and reap it; a no-op after finish()."""
        if not self.pid:
            self._reap()
            return
        import signal

        try:
            os.kill(self.pid, signal.SIGKILL)  # it holds nothing the parent needs; its file is staged
        except ProcessLookupError:
            pass
        self._reap()
