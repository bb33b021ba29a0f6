"""The symbolic layer: write the mathematics in SymPy, get exact derivatives and generated C.

A plugin author writes expressions in named states and controls (functions of time,
``dynamicsymbols("q")``), state derivatives (``q.diff(t)``), parameters (plain symbols: fixed
values, or problem parameters such as ``duration``) and time ``t``, and gets

* :class:`SymbolicComponent` — a model component (residual rows, channel contributions,
  outputs), the implicit dynamics f(x, ẋ, u) = 0 of the component contract;
* :class:`SymbolicObjective` — an objective term: an integrand ∫φ dt by the transcription's own
  quadrature (``Layout.weights``), a time average, values at chosen nodes, or one value at
  instances such as ``q(duration)``;
* :class:`SymbolicConstraint` — a path constraint (every node and collocation point), a point
  constraint (chosen nodes) or an instance constraint, with lower/upper bounds per row;
* :func:`mechanics_model` / :func:`mechanics_component` — a ``sympy.physics.mechanics`` system
  (``KanesMethod``, ``System``) as the implicit model M(x) ẋ − F(x, r) = 0;
* :func:`ramp2` — max(x, 0)², the one allowed kink (C¹);
* :func:`logistic`, :func:`logaddexp` — the logistic switch and the smooth maximum in
  overflow-free form (``log(exp(a) + exp(b))`` and ``1/(1 + exp(z))`` are rewritten to them
  before differentiation);
* :func:`clear_cache` — forget the kernels built in this process (a cold build: with a fresh
  ``$OCPKIT_CACHE``).

ocpkit derives the sparse Jacobians and the λ-weighted second derivatives (the exact Hessian of
the Lagrangian, :mod:`ocpkit.hessian`), generates node-batched C with common-subexpression
elimination, compiles it into the hash-keyed cache (:mod:`ocpkit.symbolic.kernel`), and falls
back to numpy with a one-line warning without a compiler.  Everything is exported through
:mod:`ocpkit.plugin`, imported on first use (``ocpkit --help`` never imports SymPy).

Design note: opty's problems in ocpkit
--------------------------------------

opty (csu-hmc/opty, ``opty.direct_collocation.Problem``) states a problem as SymPy equations of
motion in implicit form ``eom(x(t), x'(t), r(t), p) = 0``, the state symbols, N nodes, the node
time interval h (a number, or a symbol for a free duration), known parameters, known input
trajectories, instance constraints, bounds and the integration method.  The same problem in
ocpkit:

| opty | ocpkit |
|---|---|
| ``eom`` (M rows), states x | ``SymbolicComponent(name, {row: eom_k}, states=x, controls=r_u, parameters=known)``; the rows are the residual rows |
| ``integration_method`` | transcription ``"backward-euler"`` (f(x_{i+1}, (x_{i+1} − x_i)/h, u_{i+1})) or ``"midpoint"`` (means of both nodes): the same formulas |
| N nodes, interval h | ``Problem(n_nodes=N)``; the duration T = (N − 1)·h is the parameter ``duration`` (free: bounds (N − 1) times h's; in expressions h is ``duration/(N - 1)``) |
| known parameters | ``parameters={symbol: value}`` of the component and of the terms |
| unknown parameters p | used by terms only: ``Problem.parameters`` (NLP parameters, by name); used by the eom: a constant state p(t) with the residual ``p.diff(t)`` |
| unknown input trajectories | controls |
| known trajectories r(t) | in terms: ``known={r: values at the nodes}`` (data of the bindings); in the eom: controls fixed by per-node bounds (``Problem.control_bounds``: name → ``[(v_i, v_i, [i]), …]``) |
| instance constraints | ``SymbolicConstraint(name, [c_1 … c_o], nodes="once")``; times are numbers (fixed duration) or c·duration, on mesh nodes |
| bounds ``{x(t): (lo, hi)}`` | ``Variable`` bounds, or ``Problem.state_bounds`` / ``control_bounds`` |
| an objective in SymPy | ``SymbolicObjective``: ``kind="integral"`` integrates by the scheme's quadrature; a sum over nodes h·Σ_i φ_i is ``kind="nodes"`` over the same nodes, times ``duration/(N - 1)`` |

Free-vector order.  opty is variable-major: ``free = [x_1 at nodes 1…N, …, x_n at nodes 1…N,
u_1 …, u_q at nodes 1…N, p_1 … p_r, h]`` (its ``Problem`` docstring), so opty index
``k < n·N`` is state ``k // N`` at node ``k % N``.  ocpkit is point-major (``Layout``):
``z = [x_0 … x_{N−1} | u_0 … u_{N−1} | duration, parameters…]``, ocpkit index ``i·nx + s`` is
state s at node i.  Hence, with 0-based nodes i and states s, controls c, parameters k:

* opty ``s·N + i``            ↔ ocpkit ``i·nx + s``                 (``layout.x[i, s]``)
* opty ``n·N + c·N + i``      ↔ ocpkit ``N·nx + i·nu + c``          (``layout.u[i, c]``)
* opty ``(n + q)·N + k``      ↔ ocpkit ``layout.param(name_k)``      (parameter k)
* opty h (last)               ↔ ocpkit ``layout.param("duration")`` with T = (N − 1)·h

``layout.locate(k)`` inverts ocpkit's order.  Constraint rows: opty is equation-major,
``[eom_1 at intervals 1…N−1, …, eom_M …, c_1 … c_o]``; ocpkit is interval-major within the
dynamics, row ``i·M + k`` for equation k on interval i (``NLP.locate_row`` inverts it), then the
task's constraints in order (an instance constraint's o rows in one block).
"""

from .component import SymbolicComponent
from .expressions import SymbolicError, logaddexp, logistic, ramp2
from .kernel import clear_cache
from .mechanics import mechanics_component, mechanics_model
from .terms import SymbolicConstraint, SymbolicObjective

__all__ = [
    "SymbolicComponent",
    "SymbolicObjective",
    "SymbolicConstraint",
    "SymbolicError",
    "mechanics_model",
    "mechanics_component",
    "ramp2",
    "logistic",
    "logaddexp",
    "clear_cache",
]
