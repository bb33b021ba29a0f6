"""What a node's job is given of the run it is part of (:class:`Context`), and how a pool node's
job runs in its own process (:func:`_in_child`)."""

from __future__ import annotations

import os
import signal
import sys
from dataclasses import dataclass
from typing import Any

from .graph import Outcome


@dataclass
class Context:
    """What a job may use of the run it is part of (plain data, rebuilt in a forked child).

    Attributes
    ----------
    label : str
        Prefix of its lines (``[label] name: …``).
    quiet : bool
        No live progress lines.
    here : bool
        The job runs in the scheduler's process (then ``say`` writes to the run's stream, the
        solve handles Ctrl-C itself and ``watch`` may start an early child).
    workers : int
        CPUs the job may use for a fan-out of its own (coarse starts).
    """

    label: str = ""
    quiet: bool = False
    here: bool = False
    workers: int = 1
    stream: Any = None
    watch: Any = None
    out: str = ""  # the node's folder
    name: str = ""  # the node's name
    live: Any = None  # the run's LiveView (a node here, on a terminal)
    feed: int | None = None  # the LiveView's pipe (a forked node's progress goes there)
    chain: dict | None = None  # what the nodes of a stage chain share in memory (ocpkit.engine.stages)
    fan: bool = False  # a start of a chain's fan-out, forked from the chain's process (Ctrl-C is the chain's)

    def say(self, line: str) -> None:
        text = f"[{self.label}] {line}" if self.label else line
        if self.live is not None:
            self.live.say(text)
        elif self.feed is not None:
            from .view import PipeProgress

            PipeProgress(self.feed, "").say(text)
        else:
            print(text, file=self.stream or sys.stderr, flush=True)

    def progress(self, label: str):
        """A solve's progress callback for the live view, or None (the plain lines, as
        :class:`ocpkit.solver.Progress` prints them, when there is no view)."""
        if self.live is not None:
            return self.live.callback(self.name)
        if self.feed is not None:
            from .view import PipeProgress

            return PipeProgress(self.feed, self.name)
        return None


def _in_child(job, inputs: dict, ctx: Context) -> Outcome:
    """A pool node's job in its own process: Ctrl-C is the solve's (it stops and returns its
    iterate); outside the solve (loading, saving) it is ignored, so that a second signal cannot
    break what is being built."""
    import threading

    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, signal.SIG_IGN)
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    return job(inputs, ctx)
