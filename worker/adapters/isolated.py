"""Run an adapter in a child process that can be killed: the timeout of adapters that
run in the worker's own process (Python callables, plugins, the built-in model).

The child is started with the ``spawn`` method (never ``fork``: the worker holds a
Zenoh session, whose threads a fork would copy in an undefined state), builds the
adapter once, and then evaluates one job at a time on request over a pipe between
the two processes (local, never the network). A job that has not answered after
``timeout_s`` seconds gets the child SIGTERM, then SIGKILL after ``kill_grace_s``,
and is a ``transient`` failure (like the command adapter's timeout); the next job
starts a fresh child. A child that dies during a job (a segfault in an extension,
the OOM killer) is a ``permanent`` failure, like a command killed by a signal.
:meth:`IsolatedAdapter.cancel` (the lease was revoked) kills the child the same way
within 0.1 s plus the grace and raises :class:`JobCancelled`.
"""

from __future__ import annotations

import contextlib
import multiprocessing
import signal
import threading
import time
import traceback
from multiprocessing.connection import Connection
from multiprocessing.process import BaseProcess
from typing import Any

import numpy as np
from numpy.typing import NDArray

from altraj.common.failures import FailureClass
from altraj.worker.adapters.base import AdapterFailure, JobCancelled, Outputs, split_output
from altraj.worker.adapters.cancel import CancelSwitch
from altraj.worker.adapters.options import AdapterConfigError

START_TIMEOUT_S = 120.0  # importing numpy, scipy and the user's module on a busy node
_TRACEBACK_LINES = 50
_CANCEL_POLL_S = 0.1  # how often a running job looks for a cancellation


def _child(conn: Connection, name: str, options: dict[str, Any], context: dict[str, Any]) -> None:
    """The child's loop: build the adapter, then answer ("eval", ...) until ("close",)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the worker's to handle
    from altraj.worker.adapters.registry import load_adapter

    try:
        adapter = load_adapter(name, options, **context)
    except Exception as exc:
        conn.send(("error", f"{exc}"))
        return
    conn.send(("ready",))
    try:
        while True:
            try:
                request = conn.recv()
            except EOFError:  # the worker is gone
                return
            if request[0] == "vehicle":  # the study's vehicle (docs/protocol.md)
                try:
                    adapter.use_vehicle(request[1])
                    conn.send(("ready",))
                except Exception as exc:
                    conn.send(("error", f"{exc}"))
                continue
            if request[0] != "eval":
                return
            _, z, job_id, attempt = request
            try:
                out = adapter.evaluate(np.array(z, dtype=float), job_id=job_id, attempt=attempt)
                y, diagnostics = split_output(out)
                conn.send(("ok", y.tolist(), diagnostics))
            except AdapterFailure as exc:
                conn.send(("fail", str(exc.failure_class), exc.message, exc.log_tail))
            except Exception as exc:
                tail = "".join(traceback.format_exception(exc)).splitlines()[-_TRACEBACK_LINES:]
                message = f"{type(exc).__name__}: {exc}"
                conn.send(("fail", str(FailureClass.PERMANENT), message, "\n".join(tail)))
    finally:
        adapter.close()


class IsolatedAdapter:
    """The adapter ``name`` built with ``options`` and ``context`` in a child process,
    each evaluation limited to ``timeout_s`` seconds (module docstring)."""

    def __init__(
        self,
        name: str,
        options: dict[str, Any],
        context: dict[str, Any] | None = None,
        *,
        timeout_s: float,
        kill_grace_s: float = 5.0,
    ) -> None:
        if not timeout_s > 0:
            raise AdapterConfigError(f"adapter {name!r}: timeout must be > 0 s, got {timeout_s}")
        self.name = name
        self.timeout_s = float(timeout_s)
        self.kill_grace_s = float(kill_grace_s)
        self._args = (name, dict(options), dict(context or {}))
        self._mp = multiprocessing.get_context("spawn")
        self._proc: BaseProcess | None = None
        self._conn: Connection | None = None
        self._vehicle: dict[str, Any] | None = None  # re-sent to every fresh child
        self._switch = CancelSwitch()
        self._start()  # a configuration error shows when the worker starts, not at job 1

    def forward_vehicle_hook(self) -> None:
        """Give this wrapper the ``use_vehicle`` hook of the adapter it runs (the worker
        calls it with the study's vehicle before the first job)."""
        self.use_vehicle = self._use_vehicle

    def _use_vehicle(self, vehicle: dict[str, Any]) -> None:
        """Pass the study's vehicle to the child's adapter (and to any later child);
        its refusal is raised here as one line."""
        self._vehicle = dict(vehicle)
        self._send_vehicle()

    def _send_vehicle(self) -> None:
        if self._vehicle is None or self._conn is None:
            return
        self._conn.send(("vehicle", self._vehicle))
        reply = self._conn.recv()
        if reply[0] == "error":
            raise AdapterConfigError(reply[1])

    def _start(self) -> None:
        parent, child = self._mp.Pipe()
        proc = self._mp.Process(target=_child, args=(child, *self._args), daemon=True)
        proc.start()
        child.close()
        if not parent.poll(START_TIMEOUT_S):
            self._kill(proc)
            raise AdapterFailure(
                FailureClass.TRANSIENT, f"the adapter process did not start in {START_TIMEOUT_S} s"
            )
        try:
            reply = parent.recv()
        except EOFError:
            proc.join(1.0)
            raise AdapterFailure(
                FailureClass.TRANSIENT,
                f"the adapter process died while starting (exit code {proc.exitcode})",
            ) from None
        if reply[0] == "error":
            proc.join(self.kill_grace_s)
            raise AdapterConfigError(reply[1])
        self._proc, self._conn = proc, parent
        self._send_vehicle()

    def _kill(self, proc: BaseProcess) -> None:
        proc.terminate()
        proc.join(self.kill_grace_s)
        if proc.is_alive():
            proc.kill()
            proc.join()

    def _discard(self) -> None:
        if self._proc is not None:
            self._kill(self._proc)
        if self._conn is not None:
            self._conn.close()
        self._proc = self._conn = None

    def evaluate(self, z: NDArray[np.float64], *, job_id: str, attempt: int) -> Outputs:
        """y (and diagnostics) from the child, or a classified :class:`AdapterFailure`."""
        if self._proc is None or not self._proc.is_alive():
            self._discard()
            self._start()
        assert self._conn is not None and self._proc is not None
        self._conn.send(("eval", np.asarray(z, dtype=float).tolist(), job_id, attempt))
        with self._switch.running(job_id) as cancelled:
            self._wait_for_reply(cancelled)
        try:
            reply = self._conn.recv()
        except EOFError:
            proc = self._proc
            proc.join(1.0)
            self._discard()
            raise AdapterFailure(
                FailureClass.PERMANENT,
                f"the adapter process died during the job (exit code {proc.exitcode})",
            ) from None
        if reply[0] == "ok":
            return Outputs(np.array(reply[1], dtype=float), reply[2])
        _, cls, message, tail = reply
        raise AdapterFailure(FailureClass(cls), message, tail)

    def _wait_for_reply(self, cancelled: threading.Event) -> None:
        """Wait for the child's answer; kill it at the timeout or on cancellation."""
        assert self._conn is not None
        deadline = time.monotonic() + self.timeout_s
        while not self._conn.poll(min(_CANCEL_POLL_S, max(0.0, deadline - time.monotonic()))):
            if cancelled.is_set():
                self._discard()
                raise JobCancelled("cancelled: its process was killed")
            if time.monotonic() >= deadline:
                self._discard()
                raise AdapterFailure(
                    FailureClass.TRANSIENT,
                    f"timed out after {self.timeout_s:g} s; its process was killed",
                )

    def cancel(self, job_id: str) -> None:
        """Stop the evaluation of ``job_id`` (from another thread): :meth:`evaluate`
        kills the child and raises :class:`JobCancelled`."""
        self._switch.cancel(job_id)

    def close(self) -> None:
        """Ask the child to close its adapter and end; kill it if it does not."""
        if self._conn is not None and self._proc is not None and self._proc.is_alive():
            with contextlib.suppress(OSError):
                self._conn.send(("close",))
            self._proc.join(self.kill_grace_s)
        self._discard()
