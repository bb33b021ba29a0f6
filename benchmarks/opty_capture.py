"""Run one of opty's gallery scripts with ``opty.Problem`` intercepted (the worker of opty_gallery.py).

Run:  python benchmarks/opty_capture.py SCRIPT --out ROWS.jsonl [--inventory] [--no-ocpkit]

The script runs in the current folder (opty_gallery.py makes a clean temporary one) as
``__main__``, with matplotlib's Agg backend, ``plt.show`` and animations stubbed out, and
``numpy.loadtxt``/``numpy.savetxt`` refusing/skipping any ``*_solution.csv`` file, so a stored
solution is never used.  ``opty.Problem`` (also as ``opty.direct_collocation.Problem``) is
replaced by a subclass that

* forces opty's ``cython`` backend (also where the script asks for ``numpy``), a fresh
  ``tmp_dir`` (a cold build: generation and compilation of the constraint and Jacobian code)
  and ``parallel=False``, and times the constructor (the build);
* records the constructor's arguments (the definition the ocpkit adapter reads) and every
  ``add_option``;
* at every ``solve(free)`` records the script's initial guess, lets opty solve (timed: wall and
  CPU time of the process), and then, unless ``--no-ocpkit``, solves the same definition through
  ocpkit (:mod:`opty_adapter`) with L-BFGS and with the exact Hessian from the same guess.

Each ``solve`` call appends one JSON line to ``ROWS.jsonl`` as soon as it is done.  opty's
``create_objective_function`` is wrapped too, so that a script's own SymPy objective is known.
``--inventory`` does not solve (``solve`` returns the guess) and records what each problem uses.
"""

from __future__ import annotations

import argparse
import resource
import json
import os
import runpy
import sys
import tempfile
import time
import traceback
from pathlib import Path

HERE = Path(__file__).resolve().parent


def _cpu() -> float:
    # user + system time of this process and of its finished children (the compilers), in µs
    # resolution (os.times counts clock ticks of 10 ms)
    me, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return me.ru_utime + me.ru_stime + kids.ru_utime + kids.ru_stime


class Clock:
    """Wall and CPU time (user + system of this process) of a block."""

    def __enter__(self):
        self.w0, self.c0 = time.perf_counter(), _cpu()
        return self

    def __exit__(self, *exc):
        self.wall, self.cpu = time.perf_counter() - self.w0, _cpu() - self.c0
        return False


def _trace() -> str:
    """The current exception's traceback, its start and its end (a recursion is long)."""
    t = traceback.format_exc()
    return t if len(t) <= 4000 else t[:2000] + "\n…\n" + t[-2000:]


def _stub_plotting() -> None:
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.animation as animation
    import matplotlib.pyplot as plt

    class _NoAnimation:
        def __init__(self, *a, **k):
            pass

        def save(self, *a, **k):
            pass

        def to_jshtml(self, *a, **k):
            return ""

        def to_html5_video(self, *a, **k):
            return ""

    animation.FuncAnimation = _NoAnimation  # type: ignore[misc]
    plt.show = lambda *a, **k: None


def _guard_solution_files() -> None:
    import numpy as np

    load, save = np.loadtxt, np.savetxt

    def loadtxt(fname, *a, **k):
        if str(fname).endswith("_solution.csv"):
            raise FileNotFoundError(f"{fname}: stored solutions are not used by the benchmark")
        return load(fname, *a, **k)

    def savetxt(fname, *a, **k):
        if str(fname).endswith("_solution.csv"):
            return None
        return save(fname, *a, **k)

    np.loadtxt, np.savetxt = loadtxt, savetxt


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("script")
    ap.add_argument("--out", required=True)
    ap.add_argument("--inventory", action="store_true")
    ap.add_argument("--no-ocpkit", action="store_true")
    a = ap.parse_args()
    os.environ.setdefault("OCPKIT_MUMPS", "wheel")
    # ocpkit chooses MUMPS before cyipopt is imported; both sides then use the same IPOPT
    from ocpkit.linsolve import select_mumps

    select_mumps()
    sys.path.insert(0, str(HERE))
    import numpy as np
    import opty
    import opty.direct_collocation as dc
    import opty.utils as ou

    import opty_adapter as oa
    import opty_gallery

    _stub_plotting()
    _guard_solution_files()
    if not a.inventory and not a.no_ocpkit:
        oa.warm_up()
    script = Path(a.script).resolve()
    name = script.stem.removeprefix("plot_")
    out = Path(a.out)
    state = {"problem": 0, "solve": 0}
    base = dc.Problem
    init = base.__dict__["__init__"]
    init = getattr(init, "mthd", init)  # opty's docstring-inheriting descriptor
    import inspect

    signature = inspect.signature(init)
    captured_objectives: dict[int, dict] = {}

    orig_cof = ou.create_objective_function

    def create_objective_function(*args, **kwargs):
        obj, grad = orig_cof(*args, **kwargs)
        b = inspect.signature(orig_cof).bind(*args, **kwargs)
        b.apply_defaults()
        captured_objectives[id(obj)] = dict(b.arguments)
        return obj, grad

    ou.create_objective_function = create_objective_function
    opty.create_objective_function = create_objective_function

    def emit(row: dict) -> None:
        with open(out, "a") as fh:
            fh.write(json.dumps(row, default=str) + "\n")

    class Recording(base):
        def __init__(self, *args, **kwargs):
            b = signature.bind(self, *args, **kwargs)
            b.apply_defaults()
            arg = dict(b.arguments)
            arg.pop("self")
            asked = {"backend": arg["backend"], "parallel": arg["parallel"]}
            arg["backend"], arg["parallel"] = "cython", False
            self._bench_tmp = tempfile.mkdtemp(prefix="opty-build-")
            arg["tmp_dir"] = self._bench_tmp
            state["problem"] += 1
            self._bench_index = state["problem"]
            self._bench_options: dict = {}
            self._bench_asked = asked
            self._bench_solves = 0
            # opty's constructor names its own class (super(Problem, self)): the original while it runs
            dc.Problem = base
            try:
                with Clock() as c:
                    init(self, **arg)
            finally:
                dc.Problem = Recording
            self._bench_build = {"wall": c.wall, "cpu": c.cpu}
            self._bench_arg = arg
            self._bench_ocpkit = None

        # CPU time inside opty's callbacks by kind (the rest of a solve is IPOPT's own work);
        # counted only during a timed solve (a script's own calls, e.g. for plots, are not)
        _bench_counting = False

        def _timed(self, kind, fn, *args):
            if not self._bench_counting:
                return fn(*args)
            c0 = time.process_time()
            try:
                return fn(*args)
            finally:
                self._bench_cb[kind] += time.process_time() - c0
                self._bench_calls[kind] += 1

        def objective(self, free):
            return self._timed("objective", super().objective, free)

        def gradient(self, free):
            return self._timed("gradient", super().gradient, free)

        def constraints(self, free):
            return self._timed("constraints", super().constraints, free)

        def jacobian(self, free):
            return self._timed("jacobian", super().jacobian, free)

        def _bench_resolve(self, free, max_cpu_time=None):
            """opty's solve from another point (not a row): the cross-check of two optima, with
            IPOPT's ``max_cpu_time`` (the cap of ocpkit's solves) unless the script set one."""
            n0 = len(self.obj_value)
            capped = max_cpu_time is not None and "max_cpu_time" not in self._bench_options
            if capped:
                base.add_option(self, "max_cpu_time", float(max_cpu_time))
            try:
                sol, info = base.solve(self, np.asarray(free, float))
            finally:
                if capped:
                    base.add_option(self, "max_cpu_time", 1e20)  # IPOPT's default
            info = dict(info)
            info["iterations"] = max(len(self.obj_value) - n0 - 1, 0)
            return sol, info

        def add_option(self, key, value):
            k = key.decode() if isinstance(key, bytes) else key
            self._bench_options[k] = value.decode() if isinstance(value, bytes) else value
            return super().add_option(key, value)

        def solve(self, free, *args, **kwargs):
            state["solve"] += 1
            self._bench_solves += 1
            guess = np.array(free, dtype=float, copy=True)
            frame = sys._getframe(1)
            g = dict(frame.f_globals)
            g.update(frame.f_locals)
            arg = self._bench_arg
            try:
                defn = oa.OptyDefinition.from_problem_arguments(arg)
                unmapped = None
            except oa.AdapterError as exc:  # opty still solves it; the row says what ocpkit cannot take
                defn, unmapped = None, f"not mapped: {exc}"
            row: dict = {
                "script": name,
                "problem": self._bench_index,
                "solve": self._bench_solves,
                "row": f"{name}" + (f"#{state['solve']}" if state["solve"] > 1 else ""),
                "ipopt_defaults": os.environ.get("OPTY_GALLERY_IPOPT", "ocpkit"),
                "asked": self._bench_asked,
                "options": {k: v for k, v in self._bench_options.items()},
                "summary": defn.summary()
                if defn is not None
                else {"N": arg["num_collocation_nodes"], "method": arg["integration_method"]},
            }
            if a.inventory:
                row["objective_source"] = (
                    "create_objective_function" if id(arg["obj"]) in captured_objectives else "callable"
                )
                emit(row)
                return guess, {"status": 0, "obj_val": float(self.objective(guess)), "status_msg": b"inventory"}
            row["opty_build"] = self._bench_build if self._bench_solves == 1 else None
            kinds = ("objective", "gradient", "constraints", "jacobian")
            self._bench_cb = dict.fromkeys(kinds, 0.0)
            self._bench_calls = dict.fromkeys(kinds, 0)
            # IPOPT's own timing table (the linear solver's share), the same options as ocpkit's side
            fd, timing_file = tempfile.mkstemp(prefix="ipopt-timing-", suffix=".txt")
            os.close(fd)
            for k, v in oa.ipopt_timing_options(timing_file).items():
                base.add_option(self, k, v)
            self._bench_counting = True
            try:
                with Clock() as c:
                    sol, info = super().solve(free, *args, **kwargs)
            except Exception as exc:  # the row says why; the script goes on if it can
                row["opty"] = {"error": f"{type(exc).__name__}: {exc}"}
                emit(row)
                raise
            finally:
                self._bench_counting = False
                base.add_option(self, "print_timing_statistics", "no")
                base.add_option(self, "output_file", "")
            ipopt_timing = oa.ipopt_timing(timing_file)
            os.unlink(timing_file)
            # IPOPT's iteration count (opty's obj_value also holds iteration 0, the start)
            iterations = max(len(self.obj_value) - 1, 0)
            row["opty"] = {
                "wall": c.wall,
                "cpu": c.cpu,
                "status": int(info["status"]),
                "message": info["status_msg"].decode()
                if isinstance(info["status_msg"], bytes)
                else str(info["status_msg"]),
                "objective": float(info["obj_val"]),
                "iterations": iterations,
                "callback_time": float(sum(self._bench_cb.values())),
                "split": oa.time_split(c.cpu, self._bench_cb, self._bench_calls, iterations, ipopt_timing, None),
            }
            self.obj_value.clear()
            # opty's part at once (a timeout during ocpkit's solves keeps it); the full row replaces it
            emit(dict(row, ocpkit={"error": "did not finish (the script's time ran out)"}))
            if unmapped is not None:
                row["ocpkit"] = {"error": unmapped}
            elif not a.no_ocpkit:
                try:
                    row["ocpkit"] = oa.bench_row(
                        defn,
                        script=name,
                        problem_index=self._bench_index,
                        opty_problem=self,
                        obj=arg["obj"],
                        obj_grad=arg["obj_grad"],
                        created=captured_objectives.get(id(arg["obj"])),
                        namespace=g,
                        guess=guess,
                        options=dict(self._bench_options),
                        opty_solution=np.asarray(sol, float),
                        opty_objective=float(info["obj_val"]),
                        opty_cpu=c.cpu,
                        restated=opty_gallery.restated(name, self._bench_index),
                        ipopt_options=os.environ.get("OPTY_GALLERY_IPOPT", "ocpkit"),
                        opty_resolve=self._bench_resolve,
                        extra_options=json.loads(os.environ.get("OPTY_GALLERY_OCPKIT_OPTIONS", "{}")),
                        check_hessian=os.environ.get("OPTY_GALLERY_CHECK_HESSIAN") == "1",
                    )
                except Exception as exc:
                    row["ocpkit"] = {"error": f"{type(exc).__name__}: {exc}", "trace": _trace()}
            emit(row)
            return sol, info

    dc.Problem = Recording
    opty.Problem = Recording
    try:
        runpy.run_path(str(script), run_name="__main__")
    except SystemExit:
        pass
    except Exception as exc:
        emit({"script": name, "script_error": f"{type(exc).__name__}: {exc}", "trace": _trace()})
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
