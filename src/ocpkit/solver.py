"""IPOPT through cyipopt: options, live progress, stop on request, Result."""
from __future__ import annotations

import signal
import sys
import threading
import time
from typing import Any, Callable

import numpy as np

from .cbuild import tune_malloc
from .errors import OcpkitError
from .linsolve import ipopt_defaults, select_mumps
from .problem import Problem
from .results import Result
from .transcription import NLP, Transcription

DEFAULT_OPTIONS: dict[str, Any] = {
    "hessian_approximation": "limited-memory",
    # the L-BFGS low-rank term goes into one extended KKT matrix instead of Sherman-Morrison
    # back-solves: the same quasi-Newton model; standing's 50 starts took half the CPU time,
    # 50-interval iterations are 2-6 % cheaper (docs/benchmarks.md, "The linear algebra");
    # ignored with exact Hessians
    "limited_memory_aug_solver": "extended",
    "linear_solver": "mumps",
    "mu_strategy": "adaptive",
    "print_level": 0,
    "sb": "yes",
}


class SolverError(OcpkitError):
    """IPOPT could not be set up (bad option, missing linear solver…)."""


class Progress:
    """Live progress printer: iteration, objective, primal/dual infeasibility, elapsed time."""

    def __init__(self, stream=None, every: int = 10, label: str = "", path=None):
        """``path``: append the lines to this file instead of ``stream`` (stderr by default)."""
        self.stream = stream if stream is not None else sys.stderr
        self.path = path
        self.every, self.label = max(int(every), 1), label
        self.t0 = time.perf_counter()

    def __call__(self, it: int, obj: float, inf_pr: float, inf_du: float) -> None:
        if it % self.every == 0:
            el = time.perf_counter() - self.t0
            line = f"{self.label}iter {it:5d}  obj {obj: .6e}  inf_pr {inf_pr:.2e}  inf_du {inf_du:.2e}  {el:7.1f} s"
            if self.path is not None:
                with open(self.path, "a") as fh:
                    print(line, file=fh)
            else:
                print(line, file=self.stream, flush=True)


class _Callbacks:
    def __init__(self, nlp: NLP, progress: Callable | None, stop: threading.Event):
        self.nlp, self.progress, self.stop = nlp, progress, stop
        self.iterations = 0
        self.problem = None
        self.last_z: np.ndarray | None = None
        self.interrupted = False
        self.watch: Callable | None = None
        self.task = ""
        self.clock = (time.perf_counter(), time.process_time())

    def current_z(self) -> np.ndarray | None:
        """A copy of IPOPT's current iterate (unscaled), or None where IPOPT gives no access."""
        try:
            it = self.problem.get_current_iterate(scaled=False) if self.problem is not None else None
        except Exception:  # older IPOPT: no iterate access
            return None
        if it is None or it.get("x") is None:
            return None
        return np.array(it["x"], dtype=float)

    def iterate_result(self) -> Result:
        """The current iterate as a Result (status 5, IPOPT's "user requested stop": not a solution)."""
        z = self.current_z()
        if z is None:
            raise SolverError("IPOPT gives no access to the current iterate (cyipopt ≥ 1.4 / IPOPT ≥ 3.14 needed)")
        return make_result(self.nlp, np.clip(z, self.nlp.lb, self.nlp.ub), 5,
                           f"iterate {self.iterations} of a solve that went on", self.iterations,
                           time.perf_counter() - self.clock[0], time.process_time() - self.clock[1], self.task)

    def objective(self, z): return self.nlp.objective(z)
    def gradient(self, z): return self.nlp.gradient(z)
    def constraints(self, z): return self.nlp.constraints_fn(z)
    def jacobian(self, z): return self.nlp.jacobian(z)
    def jacobianstructure(self): return self.nlp.jacobian_structure()

    def intermediate(self, alg_mod, iter_count, obj_value, inf_pr, inf_du, mu, d_norm,
                     regularization_size, alpha_du, alpha_pr, ls_trials):
        self.iterations = iter_count
        if self.progress is not None:
            self.progress(iter_count, obj_value, inf_pr, inf_du)
        if self.watch is not None:
            self.watch(iter_count, obj_value, inf_pr, inf_du, self.iterate_result)
        if not self.stop.is_set():
            return True
        # stopping: keep this iterate (copied only now, not at every iteration)
        z = self.current_z()
        if z is not None:
            self.last_z = z
        return False


class _ExactCallbacks(_Callbacks):
    """Adds the Hessian of the Lagrangian (:mod:`ocpkit.hessian`) for ``hessian_approximation = exact``."""

    def __init__(self, nlp: NLP, progress, stop, z0: np.ndarray):
        super().__init__(nlp, progress, stop)
        from .hessian import LagrangianHessian
        self.hess = LagrangianHessian(nlp)
        self.hess.setup(z0)

    def hessianstructure(self): return self.hess.structure()
    def hessian(self, z, lagrange, obj_factor): return self.hess(z, lagrange, obj_factor)


def initial_guess(nlp: NLP, guess: dict | Result | None = None, rng: np.random.Generator | None = None,
                  random: bool = False) -> np.ndarray:
    """Build the NLP start vector.

    Without ``guess`` or ``random``: the model's neutral state and controls at every node and
    the parameters at their initial (neutral) values.

    Parameters
    ----------
    guess : Result or dict, optional
        A previous result (trajectories resampled when node counts differ, variables matched by
        name) or ``{"x": (n, nx), "u": (n, nu), "params": {...}}``.
    random : bool
        Uniformly random within the (finite) bounds, using ``rng``.
    """
    lay, prob = nlp.layout, nlp.problem
    m = prob.model
    z = np.zeros(nlp.n)
    z[lay.xp] = m.neutral_state()[None, :]
    z[lay.up] = m.neutral_controls()[None, :]
    for p in prob.all_parameters():
        z[lay.params[p.name]] = p.neutral
    if random:
        rng = rng if rng is not None else np.random.default_rng()
        lo, hi = nlp.lb.copy(), nlp.ub.copy()
        fin = np.isfinite(lo) & np.isfinite(hi)
        z[fin] = lo[fin] + (hi[fin] - lo[fin]) * rng.random(int(fin.sum()))
        z[lay.up] = np.clip(m.neutral_controls()[None, :], nlp.lb[lay.up], nlp.ub[lay.up])
    elif guess is not None:
        if isinstance(guess, Result):
            gx, gu, gp, pts = guess.x, guess.u, guess.params, guess.points
            sn, cn = guess.state_names, guess.control_names
        else:
            gx, gu, gp, pts = guess.get("x"), guess.get("u"), guess.get("params", {}), guess.get("points")
            sn, cn = guess.get("state_names", m.state_names), guess.get("control_names", m.control_names)
        static_guess = gx is not None and np.atleast_2d(gx).shape[0] == 1 and lay.n_nodes > 1
        if pts:   # a result of a scheme with interior points: every point, at its own time
            gx, gu, gtau = pts.get("x", gx), pts.get("u", gu), np.asarray(pts["tau"], float)
        else:
            gtau = None
        if gx is not None:
            gx = resample_times(np.atleast_2d(gx), lay.tau, gtau)
            pos = {n: i for i, n in enumerate(sn)}
            for j, n in enumerate(m.state_names):
                if n in pos:
                    z[lay.xp[:, j]] = gx[:, pos[n]]
        if gu is not None:
            gu = resample_times(np.atleast_2d(gu), lay.tau, gtau)
            pos = {n: i for i, n in enumerate(cn)}
            for j, n in enumerate(m.control_names):
                if n in pos:
                    z[lay.up[:, j]] = gu[:, pos[n]]
        for k, v in ({} if static_guess else (gp or {})).items():
            if k in lay.params and v is not None:
                z[lay.params[k]] = float(v)
    if lay.xdotp is not None:
        z[lay.xdotp] = nlp.transcription.derivative_guess(prob, z) if lay.n_nodes > 1 else 0.0
    return np.clip(z, nlp.lb, nlp.ub)


def resample_times(a: np.ndarray, tau_new: np.ndarray, tau_old: np.ndarray | None = None) -> np.ndarray:
    """Linearly resample rows of ``a`` ``(n_old, k)`` given at normalised times ``tau_old``
    (default: uniform on [0, 1]) to the normalised times ``tau_new`` ``(n_new,)``."""
    a = np.asarray(a, float)
    tau_new = np.asarray(tau_new, float)
    if a.shape[0] == 1:
        return np.repeat(a, tau_new.size, axis=0)
    tau_old = np.linspace(0.0, 1.0, a.shape[0]) if tau_old is None else np.asarray(tau_old, float)
    if tau_old.shape == tau_new.shape and np.array_equal(tau_old, tau_new):
        return a.copy()
    return np.stack([np.interp(tau_new, tau_old, a[:, j]) for j in range(a.shape[1])], axis=1)


def adjust_guess(nlp: NLP, z: np.ndarray, offset: dict | None = None, advance: dict | None = None,
                 time_scale: float | None = None, rates: tuple = ("*_speed",)) -> np.ndarray:
    """Modify an initial guess in place of states matched by name (fnmatch patterns).

    Parameters
    ----------
    offset : dict pattern → float
        Add a constant to the matched states at every node (e.g. move a straight run onto a
        circle: ``{"pelvis_tz": 3.7, "CP_*_z": 3.7}``).
    advance : dict parameter → list of patterns
        Add ``parameter × t_i`` at node time t_i (e.g. forward travel ``speed_x``).
    time_scale : float, optional
        Stretch the guess in time: the duration is multiplied by it and the rate states
        (``rates`` patterns, e.g. generalised velocities) divided by it — the same motion,
        slower (for a guess at a lower speed with the same stride).
    """
    import fnmatch
    lay, m = nlp.layout, nlp.problem.model
    names = m.state_names

    def match(pat):
        hits = [i for i, n in enumerate(names) if fnmatch.fnmatchcase(n, pat)]
        if not hits:
            raise OcpkitError(f"initial guess: no state matches {pat!r}")
        return hits
    z = z.copy()
    for pat, val in (offset or {}).items():
        for j in match(pat):
            z[lay.xp[:, j]] += float(val)
    if time_scale:
        ts = float(time_scale)
        if ts <= 0:
            raise OcpkitError(f"initial guess: time_scale must be > 0; got {time_scale}")
        z[lay.params["duration"]] *= ts
        for pat in rates:
            for j in match(pat):
                z[lay.xp[:, j]] /= ts
    if advance:
        T = z[lay.params["duration"]]
        t = lay.times(T)
        for par, pats in advance.items():
            v = z[lay.param(par)]
            for pat in pats:
                for j in match(pat):
                    z[lay.xp[:, j]] += v * t
    return np.clip(z, nlp.lb, nlp.ub)


def solve(problem: Problem, transcription: Transcription, options: dict | None = None,
          guess: dict | Result | np.ndarray | None = None, progress: Callable | None = None,
          stop: threading.Event | None = None, task: str = "", handle_sigint: bool = True,
          watch: Callable | None = None) -> Result:
    """Transcribe and solve with IPOPT.

    Parameters
    ----------
    options : dict
        IPOPT options, merged over :data:`DEFAULT_OPTIONS` (L-BFGS in an extended KKT system,
        MUMPS, adaptive μ) and, with a system MUMPS (:mod:`ocpkit.linsolve`), its SCOTCH ordering.
    guess : Result, dict or ndarray (NLP vector), optional
    progress : callable ``(iter, obj, inf_pr, inf_du)``, optional
    stop : threading.Event, optional
        Set it to stop after the current iteration (the result holds the last iterate).
    handle_sigint : bool
        Ctrl-C stops IPOPT cleanly and returns the current iterate (status ``-100``).
    watch : callable ``(iter, obj, inf_pr, inf_du, iterate)``, optional
        Called after every iteration; ``iterate()`` returns the current iterate as a Result
        (status 5), e.g. to start a dependent solve from it while this one goes on
        (:class:`ocpkit.paper.EarlyStart`).

    Notes
    -----
    Calls :func:`ocpkit.cbuild.tune_malloc` once (the model callbacks then reuse heap memory
    instead of page-faulting it in on every call), and :func:`ocpkit.linsolve.select_mumps`
    before cyipopt is first imported; the result's ``extra["linear_solver"]`` says which MUMPS ran.
    """
    mumps = select_mumps()
    import cyipopt

    tune_malloc()
    wall0, cpu0 = time.perf_counter(), time.process_time()
    nlp = transcription.assemble(problem)
    if isinstance(guess, np.ndarray):
        if guess.shape != (nlp.n,):
            raise SolverError(f"initial guess vector has shape {guess.shape}; the NLP has {nlp.n} variables")
        z0 = np.clip(guess, nlp.lb, nlp.ub)
    else:
        z0 = initial_guess(nlp, guess)
    stop = stop if stop is not None else threading.Event()
    opts = dict(DEFAULT_OPTIONS)
    opts.update(ipopt_defaults(mumps))
    opts.update(options or {})
    exact = opts.get("hessian_approximation") == "exact"
    cb = _ExactCallbacks(nlp, progress, stop, z0) if exact else _Callbacks(nlp, progress, stop)
    cb.watch, cb.task, cb.clock = watch, task, (wall0, cpu0)
    prob = cyipopt.Problem(n=nlp.n, m=nlp.m, problem_obj=cb, lb=nlp.lb, ub=nlp.ub, cl=nlp.cl, cu=nlp.cu)
    cb.problem = prob
    for k, v in opts.items():
        try:
            prob.add_option(k, v)
        except (TypeError, ValueError) as e:
            # TOML writes 100 for a real-valued option; IPOPT wants 100.0
            if isinstance(v, int) and not isinstance(v, bool):
                try:
                    prob.add_option(k, float(v))
                    continue
                except (TypeError, ValueError):
                    pass
            raise SolverError(f"IPOPT option {k!r} = {v!r}: {e} (unknown option or wrong type)") from None
    old = None
    interrupted = {"flag": False}
    if handle_sigint and threading.current_thread() is threading.main_thread():
        def _on_sigint(sig, frame):
            interrupted["flag"] = True
            stop.set()
        old = signal.signal(signal.SIGINT, _on_sigint)
    try:
        zs, info = prob.solve(z0)
    finally:
        if old is not None:
            signal.signal(signal.SIGINT, old)
        prob.close()
    status = int(info["status"])
    msg = info["status_msg"].decode() if isinstance(info["status_msg"], bytes) else str(info["status_msg"])
    if interrupted["flag"]:
        status, msg = -100, "interrupted by the user (Ctrl-C); current iterate saved"
        if cb.last_z is not None:
            zs = cb.last_z
    if status == 1 and "Invalid option" in msg:
        raise SolverError(msg)
    res = make_result(nlp, np.asarray(zs, float), status, msg, cb.iterations,
                      time.perf_counter() - wall0, time.process_time() - cpu0, task)
    res.extra["linear_solver"] = {**mumps.as_dict(), "pivot_order": opts.get("mumps_pivot_order")}
    return res


def make_result(nlp: NLP, z: np.ndarray, status: int, message: str, iterations: int, wall: float, cpu: float,
                task: str = "") -> Result:
    prob, lay = nlp.problem, nlp.layout
    m = prob.model
    vals = nlp.term_values(z)
    weights = [w for w, _ in prob.objectives]
    terms = {}
    for (k, v), w in zip(vals.items(), weights):
        terms[k] = {"weight": w, "value": v, "weighted": w * v}
    return Result(
        status=status, message=message, iterations=int(iterations), objective=float(nlp.objective(z)),
        terms=terms, constraint_violation=nlp.constraint_violation(z), wall_time=wall, cpu_time=cpu,
        callback_time=float(sum(nlp.timing.values())), x=z[lay.x], u=z[lay.u],
        xdot=nlp.transcription.state_derivatives(prob, z),
        params={k: float(z[i]) for k, i in lay.params.items()}, state_names=m.state_names,
        control_names=m.control_names, z=z, task=task or prob.name, model=m.name,
        transcription=nlp.transcription.name, points=point_trajectories(nlp, z),
        extra={"constraint_blocks": nlp.constraint_blocks(z), "n_variables": nlp.n, "n_constraints": nlp.m,
               "jacobian_nonzeros": nlp.pattern.nnz, "callback_calls": nlp.calls,
               "callback_seconds": dict(nlp.timing)},
    )


def point_trajectories(nlp: NLP, z: np.ndarray) -> dict | None:
    """Trajectories at every point ``{"tau", "x", "u", "xdot"}`` for a layout with interior
    points (Hermite–Simpson, Radau), else None (the node trajectories say it all)."""
    lay = nlp.layout
    if not lay.interior:
        return None
    return {"tau": lay.tau.copy(), "x": z[lay.xp], "u": z[lay.up],
            "xdot": nlp.transcription.point_state_derivatives(nlp.problem, z)}
