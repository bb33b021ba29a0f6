"""A :class:`concurrent.futures.Executor` that runs every call in its own forked process.

Why not :class:`~concurrent.futures.ProcessPoolExecutor`: its workers are reused, so a call
starts from a heap shaped by the calls that worker ran before.  IPOPT's L-BFGS path is
sensitive to the resulting last-bit differences (alignment-dependent BLAS sums): standing from
seed 1 took 2 329 or 3 313 iterations depending on which worker ran it, so a multi-start batch
was not reproducible.  Forking each call from the same parent gives every call the same start.
``max_tasks_per_child=1`` would do that with "spawn" only, which re-imports the caller's main
module (scripts without a ``__main__`` guard then fail) and reloads the model per call.

Even the parent's state at each fork matters (a fork racing with the caller's own allocations
gave seed 1 the other path), so calls are forked only while the caller is submitting or
waiting: see :meth:`ForkExecutor.submit`.

Linux only (the "fork" start method).  Results and exceptions come back pickled.
"""

from __future__ import annotations

import concurrent.futures as cf
import multiprocessing as mp
import os
import pickle
import signal
import threading
from collections import deque
from multiprocessing.connection import Connection, wait
from typing import Any, Callable, cast

from .errors import OcpkitError


class WorkerDied(OcpkitError):
    """The process running a call ended without a result (killed, crashed, ``os._exit``)."""


def _child(fn: Callable, args: tuple, kwargs: dict, conn) -> None:
    # SIGTERM is how the parent stops a call it gave up on (shutdown(cancel_futures=True)): it
    # ends the process, whatever handler the command line installed in the parent
    # (ocpkit.exits handles SIGTERM like Ctrl-C only in the command's own process)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    try:
        out = (True, fn(*args, **kwargs))
    except BaseException as e:  # noqa: BLE001 - sent to the parent and raised there
        out = (False, e)
    try:
        data = pickle.dumps(out)
    except Exception as e:  # an unpicklable result or exception
        data = pickle.dumps((False, OcpkitError(f"{getattr(fn, '__name__', fn)}: {type(e).__name__}: {e}")))
    conn.send_bytes(data)
    conn.close()


class ForkExecutor(cf.Executor):
    """Run each submitted call in a fresh forked process, at most ``max_workers`` at a time.

    Parameters
    ----------
    max_workers : int, optional
        Concurrent processes (default: the number of CPUs).
    """

    def __init__(self, max_workers: int | None = None):
        # choose (and load) IPOPT's MUMPS once here, so every call inherits it instead of
        # choosing again (≈ 0.1 s of reading libraries per process) — and all choose alike
        from .linsolve import select_mumps

        select_mumps()
        self.max_workers = max(1, int(max_workers or os.cpu_count() or 1))
        self._ctx = mp.get_context("fork")
        self._pending: deque = deque()
        self._running: dict[Any, tuple[cf.Future, Any]] = {}
        self._lock = threading.Lock()
        self._wake_r, self._wake_w = self._ctx.Pipe(duplex=False)
        self._shutdown = False
        self._thread: threading.Thread | None = None

    def submit(self, fn: Callable, /, *args, **kwargs) -> cf.Future:
        with self._lock:
            if self._shutdown:
                raise RuntimeError("cannot submit after shutdown")
            fut: cf.Future = cf.Future()
            self._pending.append((fut, fn, args, kwargs))
        # Fork in the caller's thread while there is room; later calls are forked by the
        # dispatcher right after a call ends, before its result is handed out, while the caller
        # waits.  So every fork sees the same parent state, whatever the timing.
        self._start_more()
        with self._lock:
            if self._thread is None:
                self._thread = threading.Thread(target=self._dispatch, name="ocpkit-fork-executor", daemon=True)
                self._thread.start()
        self._wake_w.send_bytes(b"x")
        return fut

    def _start_more(self) -> None:
        with self._lock:
            while self._pending and len(self._running) < self.max_workers:
                fut, fn, args, kwargs = self._pending.popleft()
                if not fut.set_running_or_notify_cancel():
                    continue
                rd, wr = self._ctx.Pipe(duplex=False)
                p = self._ctx.Process(target=_child, args=(fn, args, kwargs, wr), daemon=True)
                p.start()
                wr.close()
                self._running[rd] = (fut, p)

    def _dispatch(self) -> None:
        while True:
            self._start_more()
            with self._lock:
                if self._shutdown and not self._pending and not self._running:
                    return
                conns = list(self._running)
            # wait() returns some of the objects it was given: here only pipe Connections.
            for rd in cast("list[Connection]", wait(conns + [self._wake_r])):
                if rd is self._wake_r:
                    try:
                        while self._wake_r.poll():
                            self._wake_r.recv_bytes()
                    except EOFError:
                        pass
                    continue
                with self._lock:
                    fut, p = self._running.pop(rd)
                try:
                    ok, val = pickle.loads(rd.recv_bytes())
                except EOFError:
                    ok, val = False, WorkerDied(f"worker process died (exit code {p.exitcode})")
                rd.close()
                p.join()
                self._start_more()
                if ok:
                    fut.set_result(val)
                else:
                    fut.set_exception(val)

    def send_signal(self, sig: int) -> int:
        """Send signal ``sig`` to the process of every running call; returns how many got it.

        E.g. ``SIGINT`` after the caller's own Ctrl-C, so that calls which handle it (an IPOPT
        solve saving its iterate) stop the same way even if the signal reached only the caller.
        """
        with self._lock:
            procs = [p for _, p in self._running.values()]
        n = 0
        for p in procs:
            try:
                os.kill(p.pid, sig)
                n += 1
            except (ProcessLookupError, TypeError):  # already gone, or not started
                pass
        return n

    def shutdown(self, wait: bool = True, *, cancel_futures: bool = False) -> None:
        with self._lock:
            self._shutdown = True
            if cancel_futures:
                while self._pending:
                    self._pending.popleft()[0].cancel()
            thread = self._thread
        if thread is None:
            self._wake_r.close()
            self._wake_w.close()
            return
        try:
            self._wake_w.send_bytes(b"x")
        except OSError:
            pass
        if cancel_futures:  # stop what runs: the caller gave up on it (e.g. Ctrl-C)
            with self._lock:
                for fut, p in self._running.values():
                    p.terminate()
        if wait:
            thread.join()
            self._wake_r.close()
            self._wake_w.close()
