"""Robustness probe: the CLI as a careless or unlucky user meets it.

Each case sets up bad (or good) task, data, guess and result files, output folders, signals,
concurrent runs or broken plugins in a fresh folder, runs one ``ocpkit`` command as a
subprocess and prints: the case, the command, the exit code, the number of stderr lines, whether
a traceback appeared, and what was written into the output folder.  A case is ``ok`` when the
exit code is the expected one, stderr holds exactly one line for an error (no traceback), an
error wrote nothing (no folder left behind), and a saved result loads.

Run: ``OCPKIT_DATA=... python benchmarks/robustness_probe.py [CASE ...]`` (about a minute).
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import tempfile
import textwrap
import time
from pathlib import Path

import numpy as np

PY = sys.executable
TASK = ""  # the double-integrator task file's text (read in main)


def ocpkit(*args):
    return [PY, "-m", "ocpkit.cli", *map(str, args)]


def written(out: Path) -> str:
    if not out.exists():
        return "nothing"
    files = sorted(str(p.relative_to(out)) for p in out.rglob("*") if p.is_file())
    return ", ".join(files) if files else "empty folder"


def solved_result(d: Path) -> Path:
    """A converged double-integrator result folder (solved once, copied per case)."""
    src = Path(os.environ["PROBE_CACHE"]) / "di-result"
    if not src.exists():
        subprocess.run(ocpkit("solve", "double-integrator", "--out", src, "--quiet"), check=True, capture_output=True)
    dst = d / "guess"
    shutil.copytree(src, dst)
    return dst


def rewrite_npz(folder: Path, **change):
    with np.load(folder / "trajectories.npz") as a:
        arrays = {k: a[k] for k in a.files}
    arrays.update(change)
    np.savez(folder / "trajectories.npz", **arrays)


def task_file(d: Path, text: str, name="task.toml") -> Path:
    p = d / name
    p.write_bytes(text.encode() if isinstance(text, str) else text)
    return p


def sto(d: Path, body: str, name="data.sto") -> Path:
    p = d / name
    p.write_text(body)
    return p


STO_HEAD = "tracking\nversion=1\nnRows=3\nnColumns=2\ninDegrees=no\nendheader\ntime\ttheta\n"


def track_task(data: Path, typ="angle") -> str:
    return TASK + textwrap.dedent(f"""
        [[objectives]]
        term = "track-data"
        options = {{ file = "{data}", type = "{typ}", nodes = "all" }}
        """)


# ---------------------------------------------------------------------------- the cases
# name -> (setup(d) -> argv or (argv, env, action), expected exit codes, what is checked)
def c_duration(v):
    return lambda d: ocpkit(
        "solve",
        task_file(d, TASK.replace("[duration]\nvalue = 1.0", f"[duration]\nvalue = {v}")),
        "--out",
        d / "out",
        "--quiet",
    )


def c_replace(old, new):
    def setup(d):
        assert old in TASK, old
        return ocpkit("solve", task_file(d, TASK.replace(old, new, 1)), "--out", d / "out", "--quiet")

    return setup


def c_append(extra):
    return lambda d: ocpkit("solve", task_file(d, TASK + textwrap.dedent(extra)), "--out", d / "out", "--quiet")


def c_guess(mutate):
    def setup(d):
        g = solved_result(d)
        mutate(g)
        return ocpkit("solve", "double-integrator", "--guess", g, "--out", d / "out", "--quiet")

    return setup


def _truncate(g):
    b = (g / "trajectories.npz").read_bytes()
    (g / "trajectories.npz").write_bytes(b[: len(b) // 2])


def _mismatch(g):
    other = g.parent / "other"
    subprocess.run(ocpkit("solve", "double-integrator", "--out", other, "--quiet"), check=True, capture_output=True)
    shutil.copy(other / "trajectories.npz", g / "trajectories.npz")


def c_track(body, typ="angle"):
    return lambda d: ocpkit("solve", task_file(d, track_task(sto(d, body), typ)), "--out", d / "out", "--quiet")


def c_nonutf8_data(d):
    p = d / "data.sto"
    p.write_bytes(STO_HEAD.encode() + b"0\t0.1\n0.5\t\xff\xfe\n1\t0.3\n")
    return ocpkit("solve", task_file(d, track_task(p)), "--out", d / "out", "--quiet")


def c_cache_file(d):
    f = d / "cachefile"
    f.write_text("x")
    return ocpkit("solve", "double-integrator", "--out", d / "out", "--quiet"), {"OCPKIT_CACHE": str(f)}, None


def c_report_truncated(d):
    out = d / "out"
    g = solved_result(d)
    (out / "standing").mkdir(parents=True)
    shutil.copy(g / "trajectories.npz", out / "standing")
    text = (g / "result.json").read_text()
    (out / "standing" / "result.json").write_text(text[: len(text) // 2])
    return ocpkit("report", out)


def c_locked(d):
    """A second solve on an output folder another run is writing (the other run holds the lock)."""
    out = d / "out"
    holder = subprocess.Popen(
        [
            PY,
            "-c",
            textwrap.dedent(f"""
        import sys, time
        from ocpkit.results import output_lock
        with output_lock({str(out)!r}):
            print("locked", flush=True)
            time.sleep(30)
        """),
        ],
        stdout=subprocess.PIPE,
        text=True,
    )
    holder.stdout.readline()
    return ocpkit("solve", "double-integrator", "--out", out, "--quiet"), None, ("cleanup", holder)


def c_signal(sig):
    """A signal while IPOPT iterates (sent after the first progress line): the iterate is saved."""

    def setup(d):
        return (ocpkit("solve", "pendulum-swingup", "--out", d / "out", "--max-iter", "100000"), None, ("signal", sig))

    return setup


def c_disk_full(d):
    code = textwrap.dedent(f"""
        import errno, sys
        import ocpkit.results as r
        real = r.atomic_write_bytes
        def full(path, data):
            if str(path).startswith({str(d / "out")!r}):
                raise OSError(errno.ENOSPC, "No space left on device")
            return real(path, data)
        r.atomic_write_bytes = full
        from ocpkit.cli import main
        sys.exit(main(["solve", "double-integrator", "--out", {str(d / "out")!r}, "--quiet"]))
        """)
    return [PY, "-c", code], {"OCPKIT_RECOVERY": str(d / "recovered")}, None


def _plugin_site(d, module_text):
    site = d / "site"
    (site / "probe_broken-0.1.dist-info").mkdir(parents=True)
    (site / "probe_broken-0.1.dist-info" / "METADATA").write_text(
        "Metadata-Version: 2.1\nName: probe-broken\nVersion: 0.1\n"
    )
    (site / "probe_broken-0.1.dist-info" / "entry_points.txt").write_text("[ocpkit]\nprobe-broken = probe_broken\n")
    (site / "probe_broken.py").write_text(module_text)
    return {"PYTHONPATH": os.pathsep.join([str(site), os.environ.get("PYTHONPATH", "")])}


def c_plugin(cmd, module_text):
    def setup(d):
        env = _plugin_site(d, module_text)
        argv = ocpkit(*cmd) if cmd[0] != "solve" else ocpkit(*cmd, "--out", d / "out", "--quiet")
        return argv, env, None

    return setup


IMPORT_FAILS = "raise RuntimeError('this plugin is broken')\n"
HOOK_FAILS = "import ocpkit\n@ocpkit.hookimpl\ndef ocpkit_models():\n    raise ValueError('hook broken')\n"


NEEDS_OPTIONS = (
    "import ocpkit\nclass NeedsFile:\n    def __init__(self, file):\n        self.file = file\n"
    "@ocpkit.hookimpl\ndef ocpkit_objectives():\n    return {'probe-needs-file': NeedsFile}\n"
)


def c_tampered_so(d):
    cache = d / "cache"
    subprocess.run(
        ocpkit("solve", "double-integrator", "--out", d / "first", "--quiet"),
        check=True,
        capture_output=True,
        env={**os.environ, "OCPKIT_CACHE": str(cache)},
    )
    libs = sorted(cache.rglob("*.so"))
    for lib in libs:
        lib.write_bytes(lib.read_bytes()[:1000])
    return (
        ocpkit("solve", "double-integrator", "--out", d / "out", "--quiet"),
        {"OCPKIT_CACHE": str(cache)},
        ("check_libs", libs),
    )


CASES = {
    "control: valid solve": (lambda d: ocpkit("solve", "double-integrator", "--out", d / "out", "--quiet"), {0}),
    "control: valid guess": (c_guess(lambda g: None), {0}),
    "duration value 0": (c_duration(0), {2}),
    "duration value -1": (c_duration(-1.0), {2}),
    "bound value inf": (c_replace("nodes = [-1]\nvalue = 1.0", "nodes = [-1]\nvalue = inf"), {2}),
    "bound nodes [105] of 101": (c_replace("nodes = [-1]\nvalue = 1.0", "nodes = [105]\nvalue = 1.0"), {2}),
    'bound nodes ["x"]': (c_replace("nodes = [-1]\nvalue = 1.0", 'nodes = ["x"]\nvalue = 1.0'), {2}),
    "time_scale 0": (c_append('[initial_guess]\ntype = "neutral"\ntime_scale = 0\n'), {2}),
    'seed "x"': (c_append('[initial_guess]\ntype = "random"\nseed = "x"\n'), {2}),
    'exponent "two"': (c_replace("exponent = 2", 'exponent = "two"'), {2}),
    "unknown model": (c_replace('model = "pendulum"', 'model = "nosuch"'), {2}),
    "unknown term": (c_replace('term = "effort"', 'term = "nosuch"'), {2}),
    "unknown constraint": (c_append('[[constraints]]\ntype = "nosuch"\n'), {2}),
    "unknown transcription": (c_replace('transcription = "midpoint"', 'transcription = "nosuch"'), {2}),
    "non-UTF-8 task file": (
        lambda d: ocpkit("solve", task_file(d, b"\xff\xfe" + TASK.encode()), "--out", d / "out", "--quiet"),
        {2},
    ),
    "guess 1-D x": (c_guess(lambda g: rewrite_npz(g, x=np.zeros(5))), {2}),
    "guess all NaN": (c_guess(lambda g: rewrite_npz(g, x=np.full((101, 2), np.nan))), {2}),
    "guess truncated npz": (c_guess(_truncate), {2}),
    "guess wrong-shaped x": (c_guess(lambda g: rewrite_npz(g, x=np.zeros((101, 3)))), {2}),
    "guess result.json a list": (c_guess(lambda g: (g / "result.json").write_text("[1, 2]")), {2}),
    "guess mismatched pair": (c_guess(_mismatch), {2}),
    "data non-UTF-8": (c_nonutf8_data, {2}),
    "data header-only .sto": (c_track(STO_HEAD.replace("nRows=3", "nRows=0")), {2}),
    "data type absent": (c_track(STO_HEAD + "0\t0.1\n0.5\t0.2\n1\t0.3\n", typ="GRF"), {2}),
    "OCPKIT_CACHE is a file": (c_cache_file, {2}),
    "report on truncated result.json": (c_report_truncated, {2}),
    "check item it cannot build": (c_plugin(["check", "probe-needs-file"], NEEDS_OPTIONS), {1}),
    "second solve on a locked --out": (c_locked, {2}),
    "SIGTERM during a solve": (c_signal(signal.SIGTERM), {143}),
    "SIGINT during a solve": (c_signal(signal.SIGINT), {130}),
    "disk full at save": (c_disk_full, {2}),
    "plugin raises on import: plugins": (c_plugin(["plugins"], IMPORT_FAILS), {0}),
    "plugin raises on import: solve": (c_plugin(["solve", "double-integrator"], IMPORT_FAILS), {0}),
    "plugin raises on import: tasks": (c_plugin(["tasks"], IMPORT_FAILS), {0}),
    "plugin hook raises: plugins": (c_plugin(["plugins"], HOOK_FAILS), {0}),
    "plugin hook raises: solve": (c_plugin(["solve", "double-integrator"], HOOK_FAILS), {0}),
    "tampered cached .so": (c_tampered_so, {0}),
}


def run_case(name, setup, expected, root: Path) -> dict:
    d = root / "".join(ch if ch.isalnum() or ch in "-_." else "_" for ch in name)
    d.mkdir()
    got = setup(d)
    argv, env, action = (got, None, None) if isinstance(got, list) else got
    full_env = {**os.environ, **(env or {})}
    t0 = time.perf_counter()
    if action and action[0] == "signal":
        env2 = {**full_env, "PYTHONUNBUFFERED": "1"}
        p = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env2)
        first = p.stderr.readline()  # the first progress line: IPOPT is iterating
        p.send_signal(action[1])
        out, err = p.communicate(timeout=120)
        err = first + err
        err = "\n".join(ln for ln in err.splitlines() if " iter " not in ln and not ln.startswith("[")) + "\n"
        rc = p.returncode
    else:
        p = subprocess.run(argv, capture_output=True, text=True, env=full_env, timeout=300)
        rc, out, err = p.returncode, p.stdout, p.stderr
    wall = time.perf_counter() - t0
    lines = [ln for ln in err.splitlines() if ln.strip()]
    o = d / "out"
    notes = []
    ok = rc in expected and "Traceback" not in err
    warning_lines = [ln for ln in lines if ln.startswith("ocpkit: warning:")]
    if rc not in (0, 1):
        ok &= len(lines) - len(warning_lines) == 1
        if rc == 2 and name.startswith("report"):
            ok &= not (o / "report.md").exists() and not (o / "report.json").exists()
        elif rc == 2:
            ok &= not o.exists() or name.startswith("second solve")  # the other run's folder
    if rc in (0, 1, 130, 143) and name.startswith(
        ("control", "SIGTERM", "SIGINT", "plugin raises on import: solve", "plugin hook raises: solve", "tampered")
    ):
        from ocpkit.results import Result

        try:
            r = Result.load(o)
            notes.append(f"result status {r.status}")
        except Exception as e:  # noqa: BLE001
            ok = False
            notes.append(f"result unreadable: {e}")
    if name.startswith("plugin") and "plugins" in name:
        ok &= "broken:" in out and "probe-broken" in out
    if name == "disk full at save":
        rec = list((d / "recovered").glob("*/result.json"))
        ok &= bool(rec) and str(rec[0].parent) in err
        notes.append(f"recovered: {len(rec)} result")
    if action and action[0] == "check_libs":
        from ocpkit.cbuild import verified

        ok &= all(verified(str(lib)) for lib in action[1])
        notes.append(f"{len(action[1])} tampered libraries rebuilt")
    if action and action[0] == "cleanup":
        action[1].kill()
        action[1].wait()
    return {
        "case": name,
        "command": " ".join(
            Path(a).name if i == 0 else str(a).replace(str(root), "…")
            for i, a in enumerate(argv)
            if i != 1 or a != "-m"
        )[:110],
        "exit": rc,
        "expected": sorted(expected),
        "stderr_lines": len(lines),
        "traceback": "Traceback" in err,
        "written": written(o),
        "ok": bool(ok),
        "notes": "; ".join(notes),
        "stderr": lines[-1] if lines else "",
        "wall": wall,
    }


def main(argv=None):
    global TASK
    from ocpkit.task import find_task

    TASK = find_task("double-integrator").read_text()
    names = argv or list(CASES)
    root = Path(tempfile.mkdtemp(prefix="ocpkit-probe-"))
    os.environ["PROBE_CACHE"] = str(root / "_shared")
    (root / "_shared").mkdir()
    rows = []
    try:
        for n in names:
            setup, expected = CASES[n]
            r = run_case(n, setup, expected, root)
            rows.append(r)
            print(
                f"{'ok ' if r['ok'] else 'BAD'} {r['case']:36s} exit {r['exit']:3d} (want {r['expected']}) "
                f"stderr {r['stderr_lines']} line(s){' TRACEBACK' if r['traceback'] else ''}; "
                f"written: {r['written'][:60]}{'; ' + r['notes'] if r['notes'] else ''}",
                flush=True,
            )
            if r["stderr"]:
                print(f"      {r['stderr'][:160]}", flush=True)
    finally:
        shutil.rmtree(root, ignore_errors=True)
    bad = [r for r in rows if not r["ok"]]
    print(
        f"\n{len(rows)} cases: {len(rows) - len(bad)} ok, {len(bad)} not; "
        f"tracebacks {sum(r['traceback'] for r in rows)}, "
        f"crashes (signal exits) {sum(1 for r in rows if r['exit'] < 0)}"
    )
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
