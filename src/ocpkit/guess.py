"""Initial guesses, in one place: load, resample, adjust (offset, advance), time-scale.

* :func:`initial_guess` — an NLP start vector from a Result or named trajectories (resampled to
  the node count, variables matched by name), the model's neutral values, or uniform random
  values within the bounds;
* :func:`adjust_guess` — offsets, forward travel and time scaling of such a vector;
* :func:`perturb_guess` — a seeded smooth random perturbation of such a vector (multi-starts
  around a solution);
* :func:`prepare_guess` — what a task's ``[initial_guess]`` table asks for;
* :func:`as_trajectories` — an NLP vector as named trajectories (to start another mesh);
* :func:`resample_nodes` — linear resampling of node trajectories; :func:`resample_times` — at
  given normalised times (the points of Hermite–Simpson or Radau);
* :func:`spec_from_result` — a task spec changed to start from a result folder (studies).
"""

from __future__ import annotations

import copy
import fnmatch
from pathlib import Path
from typing import Any, Callable

import numpy as np

from .errors import OcpkitError
from .results import RESULT_JSON, Result
from .transcription import NLP


def resample_nodes(a: np.ndarray, n_new: int) -> np.ndarray:
    """Linearly resample a node trajectory ``(n_old, k)`` to ``(n_new, k)`` over normalised time."""
    a = np.asarray(a, float)
    n_old = a.shape[0]
    if n_old == n_new:
        return a.copy()
    if n_old == 1:
        return np.repeat(a, n_new, axis=0)
    t_old = np.linspace(0, 1, n_old)
    t_new = np.linspace(0, 1, n_new) if n_new > 1 else np.zeros(1)
    return np.stack([np.interp(t_new, t_old, a[:, j]) for j in range(a.shape[1])], axis=1)


def initial_guess(
    nlp: NLP, guess: dict | Result | None = None, rng: np.random.Generator | None = None, random: bool = False
) -> np.ndarray:
    """Build the NLP start vector.

    Without ``guess`` or ``random``: the model's neutral state and controls at every node and
    the parameters at their initial (neutral) values.

    Parameters
    ----------
    guess : Result or dict, optional
        A previous result (trajectories resampled when node counts differ, variables matched by
        name) or ``{"x": (n, nx), "u": (n, nu), "params": {...}}``, optionally with
        ``"points": {"tau", "x", "u"}`` (every point of a scheme with interior points).  Each
        point of this NLP gets the guess interpolated linearly at its own normalised time.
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
        gx: np.ndarray | None  # a mapping guess may lack "x" or "u"
        gu: np.ndarray | None
        if isinstance(guess, Result):
            gx, gu, gp, pts = guess.x, guess.u, guess.params, guess.points
            sn, cn = guess.state_names, guess.control_names
        else:
            gx, gu, gp, pts = guess.get("x"), guess.get("u"), guess.get("params", {}), guess.get("points")
            sn, cn = guess.get("state_names", m.state_names), guess.get("control_names", m.control_names)
        gx, gu, gp = check_guess(guess, gx, gu, gp, sn, cn)
        static_guess = gx is not None and gx.shape[0] == 1 and lay.n_nodes > 1
        if pts:  # a result of a scheme with interior points: every point, at its own time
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


def check_guess(guess, gx, gu, gp, state_names, control_names):
    """Validate the trajectories of an initial guess; returns ``(x, u, params)`` as float arrays.

    ``x`` must be ``(n_nodes, len(state_names))``, ``u`` ``(n_nodes, len(control_names))`` (the
    same node count), every value finite; ``params`` a dict of finite numbers (None skipped).

    Raises
    ------
    OcpkitError
        One line naming the guess (its result folder when it was loaded from one) and what is wrong.
    """
    src = str(getattr(guess, "source", "") or "initial guess")
    arrays = []
    n = None
    for what, a, names in (("x", gx, state_names), ("u", gu, control_names)):
        if a is None:
            arrays.append(None)
            continue
        try:
            a = np.asarray(a, dtype=float)
        except (TypeError, ValueError) as e:
            raise OcpkitError(f"{src}: guess {what} is not a numeric array ({e})") from None
        if a.ndim != 2 or a.shape[0] < 1:
            raise OcpkitError(f"{src}: guess {what} has shape {a.shape}; expected (nodes, {len(names)})")
        if a.shape[1] != len(names):
            raise OcpkitError(f"{src}: guess {what} has {a.shape[1]} columns but {len(names)} names")
        if n is not None and a.shape[0] != n:
            raise OcpkitError(f"{src}: guess x has {n} nodes but u has {a.shape[0]}")
        n = a.shape[0]
        bad = ~np.isfinite(a)
        if bad.any():
            i, j = np.argwhere(bad)[0]
            raise OcpkitError(
                f"{src}: guess {what} is not finite at node {i}, {names[j] if j < len(names) else j!r} "
                f"({int(bad.sum())} of {a.size} values)"
            )
        arrays.append(a)
    if gp is not None and not isinstance(gp, dict):
        raise OcpkitError(f"{src}: guess params must be a table of numbers; got {type(gp).__name__}")
    for k, v in (gp or {}).items():
        if v is None:
            continue
        if isinstance(v, bool) or not isinstance(v, (int, float, np.floating, np.integer)) or not np.isfinite(v):
            raise OcpkitError(f"{src}: guess parameter {k!r} = {v!r} is not a finite number")
    return arrays[0], arrays[1], gp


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


def adjust_guess(
    nlp: NLP,
    z: np.ndarray,
    offset: dict | None = None,
    advance: dict | None = None,
    time_scale: float | None = None,
    rates: tuple = ("*_speed",),
) -> np.ndarray:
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
    if time_scale is not None:
        ts = float(time_scale)
        if not ts > 0 or not np.isfinite(ts):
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


#: Fourier modes of a perturbation (:func:`perturb_guess`): k = 0 … PERTURB_MODES
PERTURB_MODES = 3


def perturb_guess(nlp: NLP, z: np.ndarray, size: float, seed: int = 0, variables: str | list = "all") -> np.ndarray:
    """A smooth random perturbation of a start vector (seeded; the same seed, the same start).

    Every selected state and control j is moved at every point by

        Δz_j(τ) = size · R_j · δ_j(τ),  δ_j(τ) = Σ_{k=0}^{K} (a_jk cos 2πkτ + b_jk sin 2πkτ),

    τ ∈ [0, 1] the point's normalised time, R_j the peak-to-peak range over the points of z_j
    minus its straight line from the first point to the last (so a translation that carries the
    travel is moved by its fluctuation within the cycle, not by the distance; a variable constant
    in ``z`` is not moved), a_jk, b_jk ~ N(0, 1/(2K+1)) (so δ_j has unit
    variance over a cycle; b_j0 = 0) and K = :data:`PERTURB_MODES`: smooth in time and periodic,
    so a periodic start stays periodic.  Each free parameter p (the duration) is scaled by
    1 + size·ε_p, ε_p ~ N(0, 1).  The result is clipped to the bounds.

    Parameters
    ----------
    nlp : NLP
    z : ndarray, shape (nlp.n,)
        The start vector.
    size : float
        The perturbation relative to each variable's range (≥ 0; 0 returns ``z`` clipped).
    seed : int
        Seed of ``numpy.random.default_rng``.
    variables : "all" or list of str
        States and controls perturbed (names or fnmatch patterns).

    Returns
    -------
    ndarray, shape (nlp.n,)
    """
    from .selection import select_names

    lay, m = nlp.layout, nlp.problem.model
    size = float(size)
    if not size >= 0 or not np.isfinite(size):
        raise OcpkitError(f"initial guess: perturb.size must be ≥ 0; got {size}")
    z = np.array(z, float)
    rng = np.random.default_rng(int(seed))
    allnames = m.state_names + m.control_names
    names = select_names(variables, allnames, "variable", m.name)
    cols = np.array([allnames.index(n) for n in names], int)
    idx = np.hstack([lay.xp, lay.up])[:, cols]  # (points, k) NLP indices
    tau = np.asarray(lay.tau, float)[:, None]
    K = PERTURB_MODES
    a = rng.normal(0.0, 1.0 / np.sqrt(2 * K + 1), (K + 1, cols.size))
    b = rng.normal(0.0, 1.0 / np.sqrt(2 * K + 1), (K + 1, cols.size))
    b[0] = 0.0
    k = np.arange(K + 1)[None, :]
    delta = np.cos(2 * np.pi * tau * k) @ a + np.sin(2 * np.pi * tau * k) @ b  # (points, k)
    V = z[idx]
    D = V - (V[:1] + tau * (V[-1:] - V[:1]))  # detrended: the line from the first to the last point
    R = D.max(axis=0) - D.min(axis=0)
    z[idx] = V + size * R[None, :] * delta
    free = [i for i in lay.params.values() if nlp.lb[i] < nlp.ub[i]]
    eps = rng.normal(0.0, 1.0, len(free))
    for i, e in zip(free, eps):
        z[i] *= 1.0 + size * e
    return np.clip(z, nlp.lb, nlp.ub)


def prepare_guess(
    task,
    guess: Result | None = None,
    seed: int | None = None,
    solve_missing: Callable[[str, Path], Result] | None = None,
    out: Path | None = None,
    nlp: NLP | None = None,
):
    """The initial guess a task's ``[initial_guess]`` asks for: neutral, random (seeded), a
    result folder, another task's result (solved by ``solve_missing`` when missing), or what a
    registered guess builder makes without a parent result (``type = "builder"``: hook
    ``ocpkit_guesses``, called as ``builder(task, None, nlp, **options)``), then
    ``offset``/``advance``/``time_scale`` (:func:`adjust_guess`), then ``perturb``
    (:func:`perturb_guess`).

    Parameters
    ----------
    task : ocpkit.task.Task
    guess : Result or callable, optional
        Use this result instead of the one the task names; a callable ``guess(task, nlp)``
        builds the start (an NLP vector, a Result or named trajectories), e.g. a pipeline's
        :class:`ocpkit.pipeline.BuiltGuess`.
    nlp : NLP, optional
        The task's NLP, if already assembled (random and adjusted guesses need one; without it
        one is assembled here).

    Returns
    -------
    Result, ndarray (an NLP vector) or None (neutral)
    """
    g = task.guess
    kind = g.get("type", "neutral")
    z: Any = guess
    if callable(guess) and not isinstance(guess, (Result, np.ndarray, dict)):
        nlp = nlp or task.transcription.assemble(task.problem)
        z = guess(task, nlp)
    elif guess is None:
        if kind == "result":
            z = Result.load(g["path"])
        elif kind == "task":
            if out is None:
                raise OcpkitError(f"{task.source}: initial guess from task {g['task']!r} needs an output folder")
            other = out.parent / g["task"]
            if (other / RESULT_JSON).exists():
                z = Result.load(other)
            elif solve_missing is not None:
                z = solve_missing(g["task"], other)
            else:
                raise OcpkitError(f"initial guess: no result of task {g['task']!r} in {other}")
        elif kind == "random":
            nlp = nlp or task.transcription.assemble(task.problem)
            s = int(g.get("seed", 0)) if seed is None else int(seed)
            z = initial_guess(nlp, random=True, rng=np.random.default_rng(s))
        elif kind == "builder":
            from .plugins import registry

            nlp = nlp or task.transcription.assemble(task.problem)
            built = registry().get("guesses", g["builder"])(task, None, nlp, **dict(g.get("options") or {}))
            z = built if isinstance(built, (Result, dict)) else np.clip(np.asarray(built, float), nlp.lb, nlp.ub)
            if isinstance(z, np.ndarray) and z.shape != (nlp.n,):
                raise OcpkitError(
                    f"{task.source}: guess builder {g['builder']!r} returned shape {z.shape}; expected ({nlp.n},)"
                )
    if g.get("offset") or g.get("advance") or g.get("time_scale") is not None:
        nlp = nlp or task.transcription.assemble(task.problem)
        z0 = z if isinstance(z, np.ndarray) else initial_guess(nlp, z)
        z = adjust_guess(nlp, z0, g.get("offset"), g.get("advance"), g.get("time_scale"))
    pert = g.get("perturb")
    if pert:
        nlp = nlp or task.transcription.assemble(task.problem)
        z0 = z if isinstance(z, np.ndarray) else initial_guess(nlp, z)
        z = perturb_guess(nlp, z0, pert.get("size", 0.0), pert.get("seed", 0), pert.get("variables", "all"))
    return z


def as_trajectories(layout, z: np.ndarray) -> dict:
    """Named trajectories ``{"x": (n_nodes, nx), "u": (n_nodes, nu), "params": {...}}`` of the
    NLP vector ``z`` ``(n,)`` (a start for a problem with another node count); with interior
    points also ``"points"`` (see :meth:`ocpkit.problem.Layout.unpack`)."""
    out = layout.unpack(z)
    out.pop("xdot", None)
    return out


def guess_table(spec: dict) -> dict:
    """The ``[initial_guess]`` table of a task spec (empty when absent)."""
    g = spec.get("initial_guess", {})
    return g if isinstance(g, dict) else {}


def guess_offset(spec: dict) -> dict:
    """``initial_guess.offset`` of a task spec as ``{pattern: float}``."""
    off = guess_table(spec).get("offset") or {}
    return {k: float(v) for k, v in off.items()}


def guess_time_scale(spec: dict) -> float:
    """``initial_guess.time_scale`` of a task spec (1.0 when absent)."""
    ts = guess_table(spec).get("time_scale")
    return 1.0 if ts is None else float(ts)


def spec_from_result(spec: dict, folder: Path, src_offset: dict | None, src_time_scale: float = 1.0) -> dict:
    """``spec`` started from the result in ``folder``.  With ``src_offset`` (the offset the
    source was itself started with) the offset is applied relative to it, ``advance`` is
    dropped (the source already moves) and ``time_scale`` is applied relative to the source's
    own (``src_time_scale``: the case's scale divided by it, so that a chain over speeds whose
    cases carry ``time_scale = v_ref / v`` starts each case from its neighbour's stride at its
    own speed; equal scales, nothing); without it (an outside result), unchanged."""
    spec = copy.deepcopy(spec)
    g = guess_table(spec)
    new: dict[str, Any] = {"type": "result", "path": str(folder)}
    if g.get("perturb"):  # the case's own start is perturbed, whichever result it starts from
        new["perturb"] = g["perturb"]
    if src_offset is None:
        for k in ("offset", "advance", "time_scale"):
            if g.get(k):
                new[k] = g[k]
    else:
        mine = guess_offset(spec)
        rel = {k: mine.get(k, 0.0) - src_offset.get(k, 0.0) for k in set(mine) | set(src_offset)}
        rel = {k: v for k, v in rel.items() if v != 0.0}
        if rel:
            new["offset"] = rel
        ts = guess_time_scale(spec) / float(src_time_scale)
        if ts != 1.0:
            new["time_scale"] = ts
    spec["initial_guess"] = new
    return spec
