"""Stopping a solve (on request or Ctrl-C) saves the current iterate; resuming reaches the same optimum."""
from __future__ import annotations

import json
import signal
import subprocess
import sys
import threading
import time

import pytest

from ocpkit.data import data_dir
from ocpkit.results import Result
from ocpkit.solver import solve
from ocpkit.task import load_task


def test_stop_request_then_resume_reaches_same_optimum(tmp_path):
    t = load_task("pendulum-swingup")
    full = solve(t.problem, t.transcription, t.solver_options)
    assert full.success
    stop = threading.Event()

    def progress(it, obj, inf_pr, inf_du):
        if it >= 15:
            stop.set()
    t2 = load_task("pendulum-swingup")
    part = solve(t2.problem, t2.transcription, t2.solver_options, progress=progress, stop=stop)
    assert not part.success and part.iterations <= 16
    part.save(tmp_path / "partial")
    t3 = load_task("pendulum-swingup")
    resumed = solve(t3.problem, t3.transcription, t3.solver_options, guess=Result.load(tmp_path / "partial").z)
    assert resumed.success
    assert resumed.objective == pytest.approx(full.objective, rel=1e-6)


@pytest.mark.skipif(not (data_dir(must_exist=False) / "runmad").is_dir(), reason="no runMaD data")
def test_ctrl_c_saves_iterate_and_exits_130(tmp_path):
    out = tmp_path / "standing"
    p = subprocess.Popen([sys.executable, "-m", "ocpkit.cli", "solve", "standing", "--out", str(out)],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    # wait until IPOPT iterates (progress lines on stderr), then interrupt
    t0 = time.time()
    seen = False
    while time.time() - t0 < 120:
        line = p.stderr.readline()
        if "iter" in line and "obj" in line:
            seen = True
            break
    assert seen, "no progress output"
    p.send_signal(signal.SIGINT)
    _, err = p.communicate(timeout=120)
    assert p.returncode == 130, err
    meta = json.loads((out / "result.json").read_text())
    assert meta["status"] == -100 and "interrupted" in meta["message"]
    r = Result.load(out)
    assert r.z.size == 448 + 1
