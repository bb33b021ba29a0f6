"""Stopping a solve (on request or Ctrl-C) saves the current iterate; resuming reaches the same optimum."""
from __future__ import annotations

import json
import os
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


def _group_pids(pgid: int) -> list[int]:
    """Live processes of process group ``pgid`` (from /proc), zombies excluded."""
    out = []
    for d in os.listdir("/proc"):
        if not d.isdigit():
            continue
        try:
            with open(f"/proc/{d}/stat") as f:
                stat = f.read()
        except OSError:
            continue
        fields = stat.rsplit(")", 1)[1].split()      # after "(comm)": state, ppid, pgrp, …
        if int(fields[2]) == pgid and fields[0] != "Z":
            out.append(int(d))
    return out


@pytest.mark.skipif(not (data_dir(must_exist=False) / "runmad").is_dir(), reason="no runMaD data")
def test_ctrl_c_during_forked_standing_batch_exits_130_and_resumes(tmp_path):
    """Ctrl-C reaches the whole foreground process group: the batch's parent and its forked
    starts.  The parent exits 130, no start outlives it, and ``--resume`` completes the batch."""
    out = tmp_path / "paper"
    cmd = [sys.executable, "-m", "ocpkit.cli", "paper", "--out", str(out), "--starts", "4", "--tasks", "standing",
           "--quiet"]
    p = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        t0 = time.time()
        while time.time() - t0 < 120 and len(_group_pids(p.pid)) < 3:   # the parent and two starts
            assert p.poll() is None, p.stderr.read()
            time.sleep(0.2)
        assert len(_group_pids(p.pid)) >= 3, "the batch's starts never ran"
        time.sleep(1.0)
        os.killpg(p.pid, signal.SIGINT)                  # what a terminal's Ctrl-C does
        _, err = p.communicate(timeout=60)
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
    assert p.returncode == 130, err
    t0 = time.time()
    while _group_pids(p.pid) and time.time() - t0 < 10:
        time.sleep(0.1)
    assert _group_pids(p.pid) == [], "a forked start outlived the interrupted batch"
    assert not (out / "standing" / "multistart.json").exists()      # no summary of a partial batch
    done = subprocess.run(cmd + ["--resume"], capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    summary = json.loads((out / "standing" / "multistart.json").read_text())
    assert [r["seed"] for r in summary["runs"]] == [0, 1, 2, 3]
    assert all(r["status"] is not None for r in summary["runs"])
