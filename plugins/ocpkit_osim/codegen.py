"""C code generation for tree multibody dynamics.

SymPy is used only per joint (rotation, translation, relative velocities/accelerations and
partial velocities as functions of that joint's coordinates, with cse on those few terms).
Everything else (recursive Newton-Euler over the tree, forward kinematics, external wrenches)
is recorded on a *tape* of scalar operations with hash-consing and constant folding of 0/+-1.
Jacobians are obtained by forward-mode differentiation of the tape (memoised per direction,
only structural non-zeros are kept).  The C emitted is split into several translation units.
"""

from __future__ import annotations

import math

import numpy as np
import sympy as sp

from .osim import CubicSpline, Constant, LinearFunction, MultiplierFunction, PolynomialFunction, euler_xyz

GENERATOR_VERSION = "ocpkit_osim-codegen-7"
#: nodes evaluated together, one per SIMD lane, by the generated tangent (Jacobian) code of the
#: inverse dynamics (4 doubles: one AVX register; the compiler splits it where AVX is missing)
LANES = 4


# ============================================================================ tape
class Tape:
    """Scalar operation tape.  Node = (op, a, b); ops: const, in, add, sub, mul, neg, sin,
    cos, spl (a = (spline id, derivative order), b = argument node)."""

    def __init__(self):
        self.ops = []
        self.args = []
        self.val = {}  # const node -> value
        self.primal = []  # created in primal mode?
        self.memo = {}
        self.cmemo = {}
        self.inputs = {}  # (array name, index) -> node
        self.input_of = {}  # node -> (array name, index)
        self.mode_primal = True
        self.ZERO = self.const(0.0)
        self.ONE = self.const(1.0)
        self.MONE = self.const(-1.0)

    # -- construction
    def _new(self, op, a=None, b=None):
        key = (op, a, b)
        n = self.memo.get(key)
        if n is not None:
            if self.mode_primal and not self.primal[n]:
                self.primal[n] = True
            return n
        n = len(self.ops)
        self.ops.append(op)
        self.args.append((a, b))
        self.primal.append(self.mode_primal)
        self.memo[key] = n
        return n

    def const(self, v):
        v = float(v)
        if v == 0.0:
            v = 0.0  # no negative zero
        n = self.cmemo.get(v)
        if n is None:
            n = len(self.ops)
            self.ops.append("const")
            self.args.append((None, None))
            self.primal.append(True)
            self.val[n] = v
            self.cmemo[v] = n
        return n

    def inp(self, arr, i):
        n = self._new("in", arr, i)
        self.inputs[(arr, i)] = n
        self.input_of[n] = (arr, i)
        return n

    def isc(self, n):
        return n in self.val

    def add(self, a, b):
        if a in self.val and b in self.val:
            return self.const(self.val[a] + self.val[b])
        if a == self.ZERO:
            return b
        if b == self.ZERO:
            return a
        if self.ops[b] == "neg":
            return self.sub(a, self.args[b][0])
        if self.ops[a] == "neg":
            return self.sub(b, self.args[a][0])
        if a > b:
            a, b = b, a
        return self._new("add", a, b)

    def sub(self, a, b):
        if a in self.val and b in self.val:
            return self.const(self.val[a] - self.val[b])
        if b == self.ZERO:
            return a
        if a == self.ZERO:
            return self.neg(b)
        if a == b:
            return self.ZERO
        if self.ops[b] == "neg":
            return self.add(a, self.args[b][0])
        return self._new("sub", a, b)

    def neg(self, a):
        if a in self.val:
            return self.const(-self.val[a])
        if self.ops[a] == "neg":
            return self.args[a][0]
        return self._new("neg", a)

    def mul(self, a, b):
        va, vb = self.val.get(a), self.val.get(b)
        if va is not None and vb is not None:
            return self.const(va * vb)
        if va == 0.0 or vb == 0.0:
            return self.ZERO
        if va == 1.0:
            return b
        if vb == 1.0:
            return a
        if va == -1.0:
            return self.neg(b)
        if vb == -1.0:
            return self.neg(a)
        # pull negations out: (-x)*y = -(x*y)
        if self.ops[a] == "neg":
            return self.neg(self.mul(self.args[a][0], b))
        if self.ops[b] == "neg":
            return self.neg(self.mul(a, self.args[b][0]))
        if va is not None and va < 0:
            return self.neg(self.mul(self.const(-va), b))
        if vb is not None and vb < 0:
            return self.neg(self.mul(a, self.const(-vb)))
        if a > b:
            a, b = b, a
        return self._new("mul", a, b)

    def sin(self, a):
        if a in self.val:
            return self.const(math.sin(self.val[a]))
        return self._new("sin", a)

    def cos(self, a):
        if a in self.val:
            return self.const(math.cos(self.val[a]))
        return self._new("cos", a)

    def spl(self, fid, order, a, splines):
        if order >= 4:
            return self.ZERO
        if a in self.val:
            return self.const(float(splines[fid].eval(self.val[a], order)))
        return self._new("spl", (fid, order), a)

    # -- vector helpers (lists of nodes)
    def dot(self, u, v):
        s = self.ZERO
        for a, b in zip(u, v):
            s = self.add(s, self.mul(a, b))
        return s

    def vadd(self, u, v):
        return [self.add(a, b) for a, b in zip(u, v)]

    def vsub(self, u, v):
        return [self.sub(a, b) for a, b in zip(u, v)]

    def vscale(self, s, u):
        return [self.mul(s, a) for a in u]

    def cross(self, u, v):
        m = self.mul
        return [
            self.sub(m(u[1], v[2]), m(u[2], v[1])),
            self.sub(m(u[2], v[0]), m(u[0], v[2])),
            self.sub(m(u[0], v[1]), m(u[1], v[0])),
        ]

    def matvec(self, R, v):  # R: 3x3 nested list
        return [self.dot(R[i], v) for i in range(3)]

    def matTvec(self, R, v):
        return [self.dot([R[0][i], R[1][i], R[2][i]], v) for i in range(3)]

    def matmul(self, A, B):
        return [[self.dot(A[i], [B[0][j], B[1][j], B[2][j]]) for j in range(3)] for i in range(3)]

    def cvec(self, v):
        return [self.const(x) for x in v]

    def cmat(self, M):
        return [[self.const(M[i][j]) for j in range(3)] for i in range(3)]


# ============================================================================ forward mode
class Differentiator:
    """Forward-mode derivatives of tape nodes w.r.t. input nodes, memoised per direction."""

    def __init__(self, tape, splines):
        self.t = tape
        self.splines = splines
        self.memo = {}  # direction node -> {node: tangent node}

    def d(self, node, direction):
        t = self.t
        memo = self.memo.setdefault(direction, {})
        # iterative post-order to avoid recursion depth issues
        stack = [node]
        while stack:
            n = stack[-1]
            if n in memo:
                stack.pop()
                continue
            op = t.ops[n]
            if op == "const":
                memo[n] = t.ZERO
                stack.pop()
                continue
            if op == "in":
                memo[n] = t.ONE if n == direction else t.ZERO
                stack.pop()
                continue
            a, b = t.args[n]
            deps = [a] if op in ("neg", "sin", "cos") else ([b] if op == "spl" else [a, b])
            missing = [x for x in deps if x not in memo]
            if missing:
                stack.extend(missing)
                continue
            stack.pop()
            saved = t.mode_primal
            if op == "add":
                r = t.add(memo[a], memo[b])
            elif op == "sub":
                r = t.sub(memo[a], memo[b])
            elif op == "neg":
                r = t.neg(memo[a])
            elif op == "mul":
                da, db = memo[a], memo[b]
                r = t.add(t.mul(da, b) if da != t.ZERO else t.ZERO, t.mul(a, db) if db != t.ZERO else t.ZERO)
            elif op in ("sin", "cos", "spl"):
                x = b if op == "spl" else a
                dx = memo[x]
                if dx == t.ZERO:
                    r = t.ZERO
                else:
                    t.mode_primal = True  # derivative of the primitive is a primal value
                    if op == "sin":
                        g = t.cos(a)
                    elif op == "cos":
                        g = t.neg(t.sin(a))
                    else:
                        fid, order = a
                        g = t.spl(fid, order + 1, b, self.splines)
                    t.mode_primal = saved
                    r = t.mul(g, dx)
            else:  # pragma: no cover
                raise RuntimeError(op)
            memo[n] = r
        return memo[node]


# ============================================================================ per-joint SymPy
_SPL_CLASSES = {}


def _spline_fn(fid, order):
    key = (fid, order)
    if key not in _SPL_CLASSES:

        def fdiff(self, argindex=1, _f=fid, _o=order):
            if _o + 1 >= 4:
                return sp.S.Zero
            return _spline_fn(_f, _o + 1)(self.args[0])

        cls = type(f"ocpspl{fid}_{order}", (sp.Function,), {"nargs": 1, "fdiff": fdiff})
        cls._ocp = (fid, order)
        _SPL_CLASSES[key] = cls
    return _SPL_CLASSES[key]


def _sym_function(f, x, splines):
    if isinstance(f, Constant):
        return sp.Float(f.value) if f.value != 0 else sp.S.Zero
    if isinstance(f, LinearFunction):
        return sp.Float(f.slope) * x + sp.Float(f.intercept)
    if isinstance(f, PolynomialFunction):
        e = sp.S.Zero
        for c in f.coefficients:
            e = e * x + sp.Float(c)
        return sp.expand(e)
    if isinstance(f, MultiplierFunction):
        return sp.Float(f.scale) * _sym_function(f.inner, x, splines)
    if isinstance(f, CubicSpline):
        if f not in splines:
            splines.append(f)
        return _spline_fn(splines.index(f), 0)(x)
    raise TypeError(f"unsupported function {f!r}")


def _rot_sym(axis, th):
    a = np.asarray(axis, float)
    nrm = np.linalg.norm(a)
    a = a / nrm
    c, s = sp.cos(th), sp.sin(th)
    K = sp.Matrix([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    aa = sp.Matrix(3, 3, lambda i, j: sp.Float(a[i] * a[j]))
    I = sp.eye(3)
    R = c * I + s * K.applyfunc(sp.Float) + (1 - c) * aa
    return R.applyfunc(sp.expand), sp.Matrix([sp.Float(v) for v in a])


def _keep(e):
    return e


def factored_joint(joint, free, dependent):
    """True for a joint moved by one free coordinate through two or more non-constant rotations
    (a walker knee): its expressions are kept factored instead of expanded.

    free: names of the free coordinates; dependent: {name: (independent, function)}."""

    def res(cn, depth=0):
        if cn in free:
            return cn
        if cn in dependent and depth < 8:
            return res(dependent[cn][0], depth + 1)
        return None

    dofs = {res(c) for c in joint.coordinates} - {None}
    rots = [
        a
        for a in joint.spatial_transform[:3]
        if a.coordinates and res(a.coordinates[0]) is not None and not isinstance(a.function, Constant)
    ]
    return len(dofs) == 1 and len(rots) >= 2


def codegen_variant(model):
    """Extra cache-key entry of models with factored joints (None otherwise: the keys and the
    generated code of all other models are unchanged)."""
    free = {c.name for c in model.coordinates}
    dep = {d.name: (d.independent, d.function) for d in getattr(model, "dependent_coordinates", [])}
    if any(factored_joint(j, free, dep) for j in model.joints):
        return "factored-multirotation-1"
    return None


def joint_symbolic(joint, free_index, locked_values, splines, dependent=None):
    """SymPy pieces of one joint.  Returns (dofs, exprs): the free coordinate indices the joint
    depends on and an ordered dict name -> list of sympy expressions.

    dependent: {coordinate: (independent coordinate, Function)} of eliminated coordinates
    (CoordinateCouplerConstraint): a dependent coordinate is replaced by the function of its
    independent one, so the joint moves with (and its partial velocities are taken w.r.t.) the
    independent coordinate."""
    dependent = dependent or {}

    def coord_sym(cn, depth=0):
        if cn in free_index:
            return sp.Symbol(f"q{free_index[cn]}")
        if cn in dependent and depth < 8:
            ind, f = dependent[cn]
            return _sym_function(f, coord_sym(ind, depth + 1), splines)
        return sp.Float(locked_values[cn])

    def free_of(cn, depth=0):
        if cn in free_index:
            return [free_index[cn]]
        if cn in dependent and depth < 8:
            return free_of(dependent[cn][0], depth + 1)
        return []

    dofs = []
    for cn in joint.coordinates:
        for k in free_of(cn):
            if k not in dofs:
                dofs.append(k)
    qs = [sp.Symbol(f"q{k}") for k in dofs]
    qds = [sp.Symbol(f"qd{k}") for k in dofs]
    qdds = [sp.Symbol(f"qdd{k}") for k in dofs]

    def coord_expr(ax):
        if not ax.coordinates:
            return sp.Float(0.0)  # function of nothing: evaluate at 0
        return coord_sym(ax.coordinates[0])

    # rotation of M w.r.t. F and angular velocity of M in M
    Rs, axes, ths = [], [], []
    for ax in joint.spatial_transform[:3]:
        x = coord_expr(ax)
        th = _sym_function(ax.function, x, splines)
        if not ax.coordinates and isinstance(ax.function, Constant) and ax.function.value == 0:
            th = sp.S.Zero
        if th == 0:
            continue
        R, a = _rot_sym(ax.axis, th)
        Rs.append(R)
        axes.append(a)
        ths.append(th)
    RFM = sp.eye(3)
    for R in Rs:
        RFM = RFM * R
    # several rotations driven by the same coordinate (a walker knee): expanding the products
    # multiplies the terms of every derivative below, so keep them factored (cse shares them)
    expand = _keep if factored_joint(joint, free_index, dependent) else sp.expand
    RFM = RFM.applyfunc(expand)

    def tdiff(e):
        return sum((sp.diff(e, q) * qd for q, qd in zip(qs, qds)), sp.S.Zero)

    omega_M = sp.zeros(3, 1)
    for i in range(len(Rs)):
        v = axes[i] * tdiff(ths[i])
        for k in range(i + 1, len(Rs)):
            v = Rs[k].T * v
        omega_M += v
    # translation of M origin in F
    tFM = sp.zeros(3, 1)
    for ax in joint.spatial_transform[3:]:
        x = coord_expr(ax)
        d = _sym_function(ax.function, x, splines)
        if d == 0:
            continue
        a = np.asarray(ax.axis, float)
        a = a / np.linalg.norm(a)
        tFM += sp.Matrix([sp.Float(v) for v in a]) * d
    RPF = euler_xyz(joint.parent_orientation)
    pPF = np.asarray(joint.parent_location, float)
    RCM = euler_xyz(joint.child_orientation)
    pCM = np.asarray(joint.child_location, float)
    RPF_s = sp.Matrix(RPF.tolist()).applyfunc(sp.Float)
    RCM_s = sp.Matrix(RCM.tolist()).applyfunc(sp.Float)
    RPC = (RPF_s * RFM * RCM_s.T).applyfunc(expand)
    cM = -(RCM.T @ pCM)
    p = sp.Matrix([sp.Float(v) for v in pPF]) + RPF_s * (tFM + RFM * sp.Matrix([sp.Float(v) for v in cM]))
    p = p.applyfunc(expand)
    omega_C = (RCM_s * omega_M).applyfunc(expand)
    v_rel = p.applyfunc(tdiff)
    a_rel = sp.Matrix([tdiff(e) + sum((sp.diff(e, qd) * qdd for qd, qdd in zip(qds, qdds)), sp.S.Zero) for e in v_rel])
    alpha = sp.Matrix(
        [tdiff(e) + sum((sp.diff(e, qd) * qdd for qd, qdd in zip(qds, qdds)), sp.S.Zero) for e in omega_C]
    )
    out = {"R": list(RPC), "p": list(p), "w": list(omega_C), "al": list(alpha), "v": list(v_rel), "a": list(a_rel)}
    for k, (q, qd) in enumerate(zip(qs, qds)):
        out[f"Sw{k}"] = [sp.diff(e, qd) for e in omega_C]
        dp = sp.Matrix([sp.diff(e, q) for e in p])
        out[f"Sv{k}"] = list((RPC.T * dp).applyfunc(expand))  # in child frame
    return dofs, out


def _to_tape(tape, expr, env, splines):
    """Convert a SymPy expression to a tape node (env: Symbol -> node)."""
    if expr in env:
        return env[expr]
    if expr.is_Number:
        return tape.const(float(expr))
    if expr.is_Symbol:
        return env[expr]
    if expr.is_Add:
        r = tape.ZERO
        for a in expr.args:
            r = tape.add(r, _to_tape(tape, a, env, splines))
        return r
    if expr.is_Mul:
        r = tape.ONE
        for a in expr.args:
            r = tape.mul(r, _to_tape(tape, a, env, splines))
        return r
    if expr.is_Pow:
        b, e = expr.args
        if e.is_Integer and int(e) > 0:
            x = _to_tape(tape, b, env, splines)
            r = x
            for _ in range(int(e) - 1):
                r = tape.mul(r, x)
            return r
        raise ValueError(f"unsupported power {expr}")
    if isinstance(expr, sp.sin):
        return tape.sin(_to_tape(tape, expr.args[0], env, splines))
    if isinstance(expr, sp.cos):
        return tape.cos(_to_tape(tape, expr.args[0], env, splines))
    if hasattr(type(expr), "_ocp"):
        fid, order = type(expr)._ocp
        return tape.spl(fid, order, _to_tape(tape, expr.args[0], env, splines), splines)
    raise ValueError(f"cannot convert {expr!r} ({type(expr)})")


# ============================================================================ model tape
class ModelTape:
    """Tape of the whole model: inverse dynamics and ground kinematics of all bodies."""

    def __init__(self, model, loaded_bodies=()):
        t = self.tape = Tape()
        self.splines = []
        self.model = model
        nd = self.ndof = len(model.coordinates)
        free_index = {c.name: i for i, c in enumerate(model.coordinates)}
        locked = {c.name: c.default_value for c in model.locked_coordinates}
        dependent = {d.name: (d.independent, d.function) for d in getattr(model, "dependent_coordinates", [])}
        self.body_names = [b.name for b in model.bodies]
        self.loaded = list(loaded_bodies)
        for b in self.loaded:
            if b not in self.body_names:
                raise KeyError(f"loaded body '{b}' not in model")
        q = [t.inp("q", i) for i in range(nd)]
        qd = [t.inp("qd", i) for i in range(nd)]
        qdd = [t.inp("qdd", i) for i in range(nd)]
        wr = [t.inp("w", i) for i in range(6 * len(self.loaded))]
        self.qn, self.qdn, self.qddn, self.wn = q, qd, qdd, wr
        inp = {}
        for i in range(nd):
            inp[sp.Symbol(f"q{i}")] = q[i]
            inp[sp.Symbol(f"qd{i}")] = qd[i]
            inp[sp.Symbol(f"qdd{i}")] = qdd[i]

        # per-joint pieces
        J = {}
        self.joint_dofs = {}
        for j in model.joints:
            dofs, ex = joint_symbolic(j, free_index, locked, self.splines, dependent)
            names, flat = [], []
            for k, v in ex.items():
                names.append((k, len(v)))
                flat.extend(v)
            repl, red = sp.cse(flat, symbols=sp.numbered_symbols("c"), optimizations=None)
            env = dict(inp)
            for s_, e_ in repl:
                env[s_] = _to_tape(t, e_, env, self.splines)
            nodes = [_to_tape(t, e_, env, self.splines) for e_ in red]
            d, pos = {}, 0
            for k, n in names:
                d[k] = nodes[pos : pos + n]
                pos += n
            d["R"] = [d["R"][0:3], d["R"][3:6], d["R"][6:9]]
            J[j.child] = (j, dofs, d)
            self.joint_dofs[j.child] = dofs

        # forward pass (body frames)
        g = [t.const(-x) for x in model.gravity]  # base acceleration = -gravity
        Z3 = [t.ZERO] * 3
        st = {"ground": dict(w=Z3, al=Z3, a=g, RG=t.cmat(np.eye(3)), O=Z3, wG=Z3, vG=Z3)}
        self.anc = {"ground": []}
        f_, n_ = {}, {}
        for b in model.bodies:
            j, dofs, d = J[b.name]
            P = st[j.parent]
            R = d["R"]
            wp = t.matTvec(R, P["w"])
            w = t.vadd(wp, d["w"])
            al = t.vadd(t.vadd(t.matTvec(R, P["al"]), d["al"]), t.cross(wp, d["w"]))
            r = d["p"]
            ap = t.vadd(P["a"], t.cross(P["al"], r))
            ap = t.vadd(ap, t.cross(P["w"], t.cross(P["w"], r)))
            ap = t.vadd(ap, t.vscale(t.const(2.0), t.cross(P["w"], d["v"])))
            ap = t.vadd(ap, d["a"])
            a = t.matTvec(R, ap)
            RG = t.matmul(P["RG"], R)
            O = t.vadd(P["O"], t.matvec(P["RG"], r))
            wG = t.vadd(P["wG"], t.matvec(RG, d["w"]))
            rG = t.matvec(P["RG"], r)
            vG = t.vadd(t.vadd(P["vG"], t.cross(P["wG"], rG)), t.matvec(P["RG"], d["v"]))
            st[b.name] = dict(w=w, al=al, a=a, RG=RG, O=O, wG=wG, vG=vG)
            self.anc[b.name] = sorted(set(self.anc[j.parent]) | set(dofs))
            # body forces in body frame, moment about body origin
            m = b.mass
            if m != 0.0 or np.any(b.inertia != 0):
                c = t.cvec(b.com)
                ac = t.vadd(a, t.vadd(t.cross(al, c), t.cross(w, t.cross(w, c))))
                f = t.vscale(t.const(m), ac)
                I = t.cmat(b.inertia)
                n = t.vadd(t.vadd(t.matvec(I, al), t.cross(w, t.matvec(I, w))), t.cross(c, f))
            else:
                f, n = list(Z3), list(Z3)
            if b.name in self.loaded:
                k = self.loaded.index(b.name)
                F = wr[6 * k : 6 * k + 3]
                M = wr[6 * k + 3 : 6 * k + 6]
                Fb = t.matTvec(RG, F)
                Mb = t.matTvec(RG, t.vsub(M, t.cross(O, F)))
                f = t.vsub(f, Fb)
                n = t.vsub(n, Mb)
            f_[b.name], n_[b.name] = f, n
        # backward pass
        tau = [t.ZERO] * nd
        for b in reversed(model.bodies):
            j, dofs, d = J[b.name]
            F, N = f_[b.name], n_[b.name]
            for k, dof in enumerate(dofs):  # a coupled dof may move several joints: sum
                tau[dof] = t.add(tau[dof], t.add(t.dot(d[f"Sw{k}"], N), t.dot(d[f"Sv{k}"], F)))
            if j.parent != "ground":
                R = d["R"]
                Fp = t.matvec(R, F)
                Np = t.vadd(t.matvec(R, N), t.cross(d["p"], Fp))
                f_[j.parent] = t.vadd(f_[j.parent], Fp)
                n_[j.parent] = t.vadd(n_[j.parent], Np)
        self.tau = tau
        self.kin = {bn: st[bn] for bn in self.body_names}
        self.diff = Differentiator(t, self.splines)

    # -- jacobian of a list of outputs w.r.t. a list of input nodes
    def subtree_rows(self):
        """rows[c]: the dofs r whose entries M[r, c] are computed (the others by symmetry):
        every structurally non-zero (r, c) with r moving a joint in the subtree of a joint moved
        by c (same joint: r >= c).  A dof moves several joints when a coupled (eliminated)
        coordinate depends on it."""
        parent = {j.child: j.parent for j in self.model.joints}
        bodies_of = {d: [] for d in range(self.ndof)}
        for b, dofs in self.joint_dofs.items():
            for d in dofs:
                bodies_of[d].append(b)

        def is_desc(b, a):
            while b != "ground":
                if b == a:
                    return True
                b = parent[b]
            return False

        def below(r, c):
            for br in bodies_of[r]:
                for bc in bodies_of[c]:
                    if br == bc and r >= c:
                        return True
                    if br != bc and is_desc(br, bc):
                        return True
            return False

        together = set()  # structurally non-zero M entries: dofs moving a common body
        for anc in self.anc.values():
            for r in anc:
                for c in anc:
                    together.add((r, c))
        rows = {}
        for c in range(self.ndof):
            rows[c] = [r for r in range(self.ndof) if (r, c) in together and (below(r, c) or not below(c, r))]
        return rows

    def jacobian(self, outputs, directions, rows=None):
        """Returns list of (row, col, node) of structural non-zeros (column-major creation).
        rows: optional {col: iterable of rows} restricting the outputs differentiated."""
        t = self.tape
        t.mode_primal = False
        ent = []
        try:
            for c, dn in enumerate(directions):
                for r, on in enumerate(outputs):
                    if rows is not None and r not in rows[c]:
                        continue
                    dn_ = self.diff.d(on, dn)
                    if dn_ != t.ZERO:
                        ent.append((r, c, dn_))
        finally:
            t.mode_primal = True
        return ent


# ============================================================================ C emission
def _lit(v):
    if v == int(v) and abs(v) < 1e15:
        return f"{int(v)}.0"
    return repr(float(v))


class CEmitter:
    def __init__(self, mt):
        self.mt = mt
        self.t = mt.tape

    def _expr(self, n, ref):
        t = self.t
        op = t.ops[n]
        a, b = t.args[n]
        if op == "add":
            return f"{ref(a)} + {ref(b)}"
        if op == "sub":
            return f"{ref(a)} - {ref(b)}"
        if op == "mul":
            return f"{ref(a)} * {ref(b)}"
        if op == "neg":
            return f"-{ref(a)}"
        if op == "sin":
            return f"sin({ref(a)})"
        if op == "cos":
            return f"cos({ref(a)})"
        if op == "spl":
            return f"ocp_spl{a[0]}_{a[1]}({ref(b)})"
        raise RuntimeError(op)

    def needed(self, roots, stop=None):
        """Nodes (non-const, non-input) needed to compute roots, ascending (topological)
        order; nodes in `stop` are treated as available."""
        t = self.t
        seen = set()
        stack = list(roots)
        while stack:
            n = stack.pop()
            if n in seen or n in t.val or t.ops[n] == "in":
                continue
            if stop is not None and n in stop:
                continue
            seen.add(n)
            a, b = t.args[n]
            op = t.ops[n]
            if op in ("neg", "sin", "cos"):
                stack.append(a)
            elif op == "spl":
                stack.append(b)
            else:
                stack.append(a)
                stack.append(b)
        return sorted(seen)

    def ref_factory(self, local, store=None, extra=None):
        t = self.t

        def ref(n):
            if extra is not None and n in extra and n not in local:
                return extra[n]
            if n in t.val:
                v = t.val[n]
                return f"({_lit(v)})" if v < 0 else _lit(v)
            if t.ops[n] == "in":
                arr, i = t.args[n]
                return f"{arr}[{i}]"
            if store is not None and n in store and n not in local:
                return f"wk[{store[n]}]"
            return f"x{n}"

        return ref

    def body(self, roots, assigns, store=None, save=None, save_fmt="wk[{}]", extra=None):
        """C statements computing `assigns` = list of (lvalue, node).  store: node -> work
        index readable (wk[]); save: node -> work index to write."""
        t = self.t
        stop = set(store) if store else set()
        if extra:
            stop |= set(extra)
        nodes = self.needed(roots, stop=stop or None)
        local = set(nodes)
        ref = self.ref_factory(local, store, extra)
        lines = []
        for n in nodes:
            lines.append(f"  const double x{n} = {self._expr(n, ref)};")
            if save is not None and n in save:
                lines.append(f"  {save_fmt.format(save[n])} = x{n};")
        if save is not None:
            for n, k in save.items():
                if t.ops[n] == "in":
                    lines.append(f"  {save_fmt.format(k)} = {ref(n)};")
        for lv, n in assigns:
            lines.append(f"  {lv} = {ref(n)};")
        return lines

    def body_vec(self, roots, assigns, store, scale=None):
        """:data:`LANES`-lane (SIMD) version for tangent code: every primal value and input is
        read from the interleaved work array (WK(k) = node k of the LANES nodes); assigns is a
        list of (lvalues, one per lane, node).  With ``scale`` (a work index), every assigned
        value is multiplied by WK(scale)."""
        t = self.t
        nodes = self.needed(roots, stop=set(store))

        def ref(n):
            if n in t.val:
                return f"VC({_lit(t.val[n])})"
            if n in store:
                return f"WK({store[n]})"
            return f"x{n}"

        lines = []
        for n in nodes:
            op = t.ops[n]
            if op in ("sin", "cos", "spl", "in"):
                raise RuntimeError("non-arithmetic node in tangent code")
            lines.append(f"  const vnd x{n} = {self._expr(n, ref)};")
        sc = "" if scale is None else f" * WK({scale})"
        for lvs, n in assigns:
            if n in t.val and scale is None:
                lines.append("  " + " ".join(f"{lv} = {_lit(t.val[n])};" for lv in lvs))
            else:
                sets = " ".join(f"{lv} = t_[{L}];" for L, lv in enumerate(lvs))
                lines.append(f"  {{ const vnd t_ = {ref(n)}{sc}; {sets} }}")
        return lines

    def spline_header(self):
        out = ["#include <math.h>", ""]
        for k, s in enumerate(self.mt.splines):
            n = len(s.x)
            arr = lambda nm, v: f"static const double ocp_s{k}_{nm}[{n}] = {{{', '.join(repr(float(x)) for x in v)}}};"
            out += [arr("x", s.x), arr("y", s.y), arr("b", s.b), arr("c", s.c), arr("d", s.d)]
            out.append(
                f"static inline int ocp_s{k}_seg(double x) {{ int lo = 0, hi = {n - 2};"
                f" while (lo < hi) {{ int mid = (lo + hi + 1) / 2; if (ocp_s{k}_x[mid] <= x) lo = mid;"
                f" else hi = mid - 1; }} return lo; }}"
            )
            X, Y, B, C, D = (f"ocp_s{k}_{c}" for c in "xybcd")
            out.append(
                f"static inline double ocp_spl{k}_0(double x) {{"
                f" if (x < {X}[0]) return {Y}[0] + {B}[0] * (x - {X}[0]);"
                f" if (x > {X}[{n - 1}]) return {Y}[{n - 1}] + {B}[{n - 1}] * (x - {X}[{n - 1}]);"
                f" int i = ocp_s{k}_seg(x); double h = x - {X}[i];"
                f" return {Y}[i] + h * ({B}[i] + h * ({C}[i] + h * {D}[i])); }}"
            )
            out.append(
                f"static inline double ocp_spl{k}_1(double x) {{"
                f" if (x < {X}[0]) return {B}[0];"
                f" if (x > {X}[{n - 1}]) return {B}[{n - 1}];"
                f" int i = ocp_s{k}_seg(x); double h = x - {X}[i];"
                f" return {B}[i] + h * (2.0 * {C}[i] + 3.0 * {D}[i] * h); }}"
            )
            out.append(
                f"static inline double ocp_spl{k}_2(double x) {{"
                f" if (x < {X}[0] || x > {X}[{n - 1}]) return 0.0;"
                f" int i = ocp_s{k}_seg(x); double h = x - {X}[i];"
                f" return 2.0 * {C}[i] + 6.0 * {D}[i] * h; }}"
            )
            out.append(
                f"static inline double ocp_spl{k}_3(double x) {{"
                f" if (x < {X}[0] || x > {X}[{n - 1}]) return 0.0;"
                f" return 6.0 * {D}[ocp_s{k}_seg(x)]; }}"
            )
        return "\n".join(out) + "\n"


def _balance(groups_cost, nbins):
    """Greedy assignment of items (index, cost) into nbins bins; returns list of lists."""
    bins = [[] for _ in range(nbins)]
    load = [0] * nbins
    for i, c in sorted(groups_cost, key=lambda x: -x[1]):
        k = int(np.argmin(load))
        bins[k].append(i)
        load[k] += c
    return [sorted(b) for b in bins if b]


def generate(model, loaded_bodies=(), target_stmts=2500):
    """Generate the C sources.  Returns (files: {name: text}, meta: dict)."""
    mt = ModelTape(model, loaded_bodies)
    t = mt.tape
    nd = mt.ndof
    nw = len(mt.wn)
    em = CEmitter(mt)
    files = {"ocp_splines.h": em.spline_header()}
    SIG_IN = "const double *q, const double *qd, const double *qdd, const double *w"
    hdr = ['#include "ocp_splines.h"', ""]
    vhdr = [
        '#include "ocp_splines.h"',
        f"typedef double vnd __attribute__((vector_size({8 * LANES})));",
        f"#define VC(c) ((vnd){{{', '.join(['c'] * LANES)}}})",
        f"#define WK(k) (*(const vnd *)(wk + {LANES} * (k)))",
        "",
    ]

    # ---------------- tau Jacobian entries, by input block
    blocks = {"q": mt.qn, "qdot": mt.qdn, "qddot": mt.qddn, "wrench": mt.wn}
    jac = {}
    lower = mt.subtree_rows()
    for key, dirs in blocks.items():
        ent = mt.jacobian(mt.tau, dirs, rows=lower if key == "qddot" else None)
        ent.sort(key=lambda e: (e[0], e[1]))
        jac[key] = ent
    # M = dtau/dqdd is symmetric: complete the pattern by transposition
    have = {(e[0], e[1]) for e in jac["qddot"]}
    full = sorted(have | {(c, r) for r, c in have})
    pos = {rc: i for i, rc in enumerate(full)}
    computed = [e for e in jac["qddot"]]
    jac["qddot"] = [(r, c, None) for r, c in full]
    mirrors = [(pos[(r, c)], pos[(c, r)]) for r, c in full if (r, c) not in have]
    qdd_nodes = {(e[0], e[1]): e[2] for e in computed}
    jac_qdd_computed = [(r, c, qdd_nodes[(r, c)]) for r, c in full if (r, c) in have]
    patterns = {k: ([e[0] for e in v], [e[1] for e in v]) for k, v in jac.items()}

    # ---------------- kinematics (ground) of all bodies
    nb = len(mt.body_names)
    kin_out = []  # flat per body: O(3) R(9) v(3) w(3)
    for bn in mt.body_names:
        s = mt.kin[bn]
        kin_out += s["O"] + [s["RG"][i][j] for i in range(3) for j in range(3)] + s["vG"] + s["wG"]
    pos_out = []
    for bn in mt.body_names:
        s = mt.kin[bn]
        pos_out += s["O"] + [s["RG"][i][j] for i in range(3) for j in range(3)]
    # kinematic jacobians: d(O,R,v,w)/dq and d(v,w)/dqd
    kq = mt.jacobian(kin_out, mt.qn)
    vw_out = []
    for b in range(nb):
        vw_out += kin_out[18 * b + 12 : 18 * b + 18]
    kqd = mt.jacobian(vw_out, mt.qdn)

    # ---------------- primal functions
    src = list(hdr)
    # residual only
    src.append(f"static void ocp_tau1({SIG_IN}, double *tau) {{")
    src += em.body(mt.tau, [(f"tau[{i}]", n) for i, n in enumerate(mt.tau)])
    src.append("}")
    src.append(
        "void ocp_tau(int n, const double *Q, const double *QD, const double *QDD, const double *W, double *TAU) {"
    )
    src.append(
        f"  for (int k = 0; k < n; ++k) ocp_tau1(Q + k * {nd}, QD + k * {nd}, QDD + k * {nd}, "
        f"W + k * {max(nw, 0)}, TAU + k * {nd});"
    )
    src.append("}")
    # forward kinematics (positions, rotations)
    src.append("static void ocp_pose1(const double *q, double *out) {")
    src += em.body(pos_out, [(f"out[{i}]", n) for i, n in enumerate(pos_out)])
    src.append("}")
    src.append("void ocp_pose(int n, const double *Q, double *OUT) {")
    src.append(f"  for (int k = 0; k < n; ++k) ocp_pose1(Q + k * {nd}, OUT + k * {12 * nb});")
    src.append("}")

    # ---------------- tau jacobian: primal with stores, then groups
    all_ent = (
        [("Jq", e) for e in jac["q"]]
        + [("Jqd", e) for e in jac["qdot"]]
        + [("Jqdd", e) for e in jac_qdd_computed]
        + [("Jw", e) for e in jac["wrench"]]
    )
    idx_in_block = {}
    for key, arr in (("q", "Jq"), ("qdot", "Jqd"), ("qddot", "Jqdd"), ("wrench", "Jw")):
        for k, e in enumerate(jac[key]):
            idx_in_block[(arr, e[0], e[1])] = k
    nnz = {k: len(v) for k, v in jac.items()}
    # group by (array, column)
    colgroups = {}
    for arr, e in all_ent:
        colgroups.setdefault((arr, e[1]), []).append(e)
    kin_body = {b: [] for b in range(nb)}  # per body: (array, row within body, col, node)
    for e in kq:
        kin_body[e[0] // 18].append(("Kq", e[0] % 18, e[1], e[2]))
    for e in kqd:
        kin_body[e[0] // 6].append(("Kqd", e[0] % 6, e[1], e[2]))

    def group_cost(ents):
        return max(1, len(em.needed([e[2] for e in ents], stop=primal_set)))

    primal_set = set(i for i in range(len(t.ops)) if t.primal[i])

    def make_groups(cg, nstmt_target):
        items = list(cg.keys())
        costs = [(i, group_cost(cg[k])) for i, k in enumerate(items)]
        total = sum(c for _, c in costs)
        nb_ = max(1, int(math.ceil(total / nstmt_target)))
        return [[items[i] for i in b] for b in _balance(costs, nb_)], total

    tau_groups, tau_cost = make_groups(colgroups, target_stmts)

    def primal_refs(groups, cg):
        refs = set()
        for grp in groups:
            roots = [e[2] for k in grp for e in cg[k]]
            for n in em.needed(roots, stop=primal_set):
                a, b = t.args[n]
                op = t.ops[n]
                for x in (a,) if op in ("neg", "sin", "cos") else (b,) if op == "spl" else (a, b):
                    if x in primal_set and x not in t.val and t.ops[x] != "in":
                        refs.add(x)
            for e in roots:
                if e in primal_set and e not in t.val and t.ops[e] != "in":
                    refs.add(e)
        return refs

    # tau jac: LANES nodes at a time (SIMD lanes) in the tangent code
    refs = primal_refs(tau_groups, colgroups)
    for grp in tau_groups:  # inputs used directly by tangent code are also packed into wk
        for n in em.needed([e[2] for k in grp for e in colgroups[k]], stop=primal_set):
            a, b = t.args[n]
            for x in (a,) if t.ops[n] == "neg" else (a, b):
                if x is not None and not isinstance(x, tuple) and t.ops[x] == "in":
                    refs.add(x)
        for k in grp:
            for e in colgroups[k]:
                if t.ops[e[2]] == "in":
                    refs.add(e[2])
    store = {n: i for i, n in enumerate(sorted(refs))}
    nwk_tau = max(1, len(store))
    SIG_V = "const double *wk, " + ", ".join(
        f"double *{arr}{L}" for L in range(LANES) for arr in ("Jq", "Jqd", "Jqdd", "Jw")
    )
    for gi, grp in enumerate(tau_groups):
        assigns, roots = [], []
        for k in grp:
            arr = k[0]
            for e in colgroups[k]:
                ix = idx_in_block[(arr, e[0], e[1])]
                assigns.append(([f"{arr}{L}[{ix}]" for L in range(LANES)], e[2]))
                roots.append(e[2])
        lines = vhdr + [f"void ocp_jt_g{gi}({SIG_V}) {{"]
        lines += em.body_vec(roots, assigns, store, scale=nwk_tau)
        lines.append("}")
        files[f"ocp_jt_g{gi}.c"] = "\n".join(lines) + "\n"
        src.append(f"void ocp_jt_g{gi}({SIG_V});")
    src.append(f"static void ocp_jt_prim({SIG_IN}, double *wk, double *pout) {{")
    src += em.body(
        list(store.keys()) + list(mt.tau),
        [(f"pout[{i}]", n) for i, n in enumerate(mt.tau)],
        save=store,
        save_fmt=f"wk[{LANES} * {{}}]",
    )
    src.append("}")
    src.append(
        "void ocp_taujac(int n, const double *Q, const double *QD, const double *QDD, "
        "const double *W, double *TAU, double *JQ, double *JQD, double *JQDD, double *JW, "
        "long ldq, long ldqd, long ldqdd, long ldw, double scale) {"
    )
    # work slot nwk_tau holds the factor of every Jacobian entry
    src.append(f"  double wk[{LANES} * {nwk_tau + 1}] __attribute__((aligned({8 * LANES})));")
    src.append(f"  for (int L = 0; L < {LANES}; ++L) wk[{LANES} * {nwk_tau} + L] = scale;")
    src.append(
        f"  double sT[{nd}], sJq[{max(1, nnz['q'])}], sJqd[{max(1, nnz['qdot'])}], "
        f"sJqdd[{max(1, nnz['qddot'])}], sJw[{max(1, nnz['wrench'])}];"
    )
    src.append(f"  double *Jq[{LANES}], *Jqd[{LANES}], *Jqdd[{LANES}], *Jw[{LANES}];")
    src.append(f"  for (int k = 0; k < n; k += {LANES}) {{")
    # lanes past the last node repeat node k and write to scratch rows
    src.append(f"    for (int L = 0; L < {LANES}; ++L) {{")
    src.append("      const int real = k + L < n, kl = real ? k + L : k;")
    src.append(
        f"      ocp_jt_prim(Q + kl * {nd}, QD + kl * {nd}, QDD + kl * {nd}, W + kl * {nw}, wk + L, "
        f"real ? TAU + kl * {nd} : sT);"
    )
    src.append(
        "      Jq[L] = real ? JQ + kl * ldq : sJq; Jqd[L] = real ? JQD + kl * ldqd : sJqd; "
        "Jqdd[L] = real ? JQDD + kl * ldqdd : sJqdd; Jw[L] = real ? JW + kl * ldw : sJw;"
    )
    src.append("    }")
    args = ", ".join(f"{arr}[{L}]" for L in range(LANES) for arr in ("Jq", "Jqd", "Jqdd", "Jw"))
    for gi in range(len(tau_groups)):
        src.append(f"    ocp_jt_g{gi}(wk, {args});")
    if mirrors:
        src.append(f"    for (int L = 0; L < {LANES}; ++L) {{")
        src.append("      double *M = Jqdd[L];")
        src += [f"      M[{d}] = M[{s_}];" for d, s_ in mirrors]
        src.append("    }")
    src.append("  }")
    src.append("}")

    # kinematics jac: one function per body, evaluated in tree order for the requested bodies
    # and their ancestors; a body reads its ancestors' derivative values from their blocks
    # (output slot if requested, scratch otherwise).  Blocks are dense in ndof:
    # Kq (18, nd) rows O, R (row-major), v, omega; Kqd (6, nd) rows v, omega.
    parent_idx = []
    pmap = {j.child: j.parent for j in model.joints}
    for bn in mt.body_names:
        pb = pmap[bn]
        parent_idx.append(-1 if pb == "ground" else mt.body_names.index(pb))
    anc_of = {}
    for b in range(nb):
        a, chain = parent_idx[b], []
        while a >= 0:
            chain.append(a)
            a = parent_idx[a]
        anc_of[b] = chain
    refs = set()
    refs_of = {b: set() for b in range(nb)}  # primal values each body's tangent code reads
    extra_for = {}
    for b in range(nb):
        ex = {}
        for a in reversed(anc_of[b]):
            for arr, r, c, node in kin_body[a]:
                if node not in t.val and t.ops[node] != "in" and not t.primal[node]:
                    ex[node] = f"{'KQB' if arr == 'Kq' else 'KQDB'}[{a}][{r * nd + c}]"
        extra_for[b] = ex
        roots = [x[3] for x in kin_body[b]]
        for n_ in em.needed(roots, stop=primal_set | set(ex)):
            a_, b_ = t.args[n_]
            for x in (a_,) if t.ops[n_] == "neg" else (a_, b_):
                if x in primal_set and x not in t.val and t.ops[x] != "in":
                    refs_of[b].add(x)
        for x in roots:
            if x in primal_set and x not in t.val and t.ops[x] != "in":
                refs_of[b].add(x)
        refs |= refs_of[b]
    store = {n_: i for i, n_ in enumerate(sorted(refs))}
    nwk_kin = max(1, len(store))
    # the loaded bodies and their ancestors: a primal computing only what they need
    closure = sorted({a for bn in mt.loaded for a in [mt.body_names.index(bn)] + anc_of[mt.body_names.index(bn)]})
    SIG_K = "const double *q, const double *qd, const double *wk, double *const *KQB, double *const *KQDB"
    body_src = {}
    for b in range(nb):
        assigns = [(f"{'KQB' if arr == 'Kq' else 'KQDB'}[{b}][{r * nd + c}]", node) for arr, r, c, node in kin_body[b]]
        lines = [f"void ocp_jk_b{b}({SIG_K}) {{"]
        lines += em.body([a[1] for a in assigns], assigns, store=store, extra=extra_for[b])
        lines.append("}")
        body_src[b] = lines
    costs = [(b, len(body_src[b])) for b in range(nb)]
    total = sum(c for _, c in costs)
    kin_files = _balance(costs, max(1, int(math.ceil(total / target_stmts))))
    kin_cost = total
    for fi, grp in enumerate(kin_files):
        lines = list(hdr)
        for b in grp:
            lines += body_src[b]
        files[f"ocp_jk_f{fi}.c"] = "\n".join(lines) + "\n"
    for b in range(nb):
        src.append(f"void ocp_jk_b{b}({SIG_K});")
    src.append("static void ocp_jk_prim(const double *q, const double *qd, double *wk, double *pout) {")
    src += em.body(list(store.keys()) + list(kin_out), [(f"pout[{i}]", n_) for i, n_ in enumerate(kin_out)], save=store)
    src.append("}")
    sub_store = {n_: store[n_] for b in closure for n_ in sorted(refs_of[b])}
    sub_out = [(f"pout[{18 * b + r}]", kin_out[18 * b + r]) for b in closure for r in range(18)]
    src.append("static void ocp_jk_prim_loaded(const double *q, const double *qd, double *wk, double *pout) {")
    src += em.body(list(sub_store.keys()) + [x[1] for x in sub_out], sub_out, save=sub_store)
    src.append("}")
    flags = ", ".join("1" if b in closure else "0" for b in range(nb))
    src.append(f"static const int ocp_loaded_closure[{nb}] = {{{flags}}};")
    src.append(f"static const int ocp_parent[{nb}] = {{{', '.join(str(p_) for p_ in parent_idx)}}};")
    src.append(
        "void ocp_kinjac(int n, const double *Q, const double *QD, int nsel, const int *sel, "
        "double *KIN, double *KQ, double *KQD) {"
    )
    src.append(f"  double wk[{nwk_kin}];")
    src.append(f"  double scq[{nb * 18 * nd}], scqd[{nb * 6 * nd}];")
    src.append(f"  double *kqb[{nb}], *kqdb[{nb}];")
    src.append(f"  int need[{nb}] = {{0}}, slot[{nb}];")
    src.append(f"  for (int b = 0; b < {nb}; ++b) slot[b] = -1;")
    src.append(
        "  for (int j = 0; j < nsel; ++j) { slot[sel[j]] = j;"
        " for (int b = sel[j]; b >= 0; b = ocp_parent[b]) need[b] = 1; }"
    )
    # with only loaded bodies (and ancestors) needed, the shorter primal (KIN rows of the other
    # bodies are then not written)
    src.append("  int sub = 1;")
    src.append(f"  for (int b = 0; b < {nb}; ++b) if (need[b] && !ocp_loaded_closure[b]) sub = 0;")
    src.append("  for (int k = 0; k < n; ++k) {")
    src.append(f"    const double *q = Q + k * {nd}, *qd = QD + k * {nd};")
    src.append(f"    if (sub) ocp_jk_prim_loaded(q, qd, wk, KIN + k * {18 * nb});")
    src.append(f"    else ocp_jk_prim(q, qd, wk, KIN + k * {18 * nb});")
    src.append(f"    for (int b = 0; b < {nb}; ++b) {{")
    src.append(f"      kqb[b] = slot[b] >= 0 ? KQ + ((long)k * nsel + slot[b]) * {18 * nd} : scq + b * {18 * nd};")
    src.append(f"      kqdb[b] = slot[b] >= 0 ? KQD + ((long)k * nsel + slot[b]) * {6 * nd} : scqd + b * {6 * nd};")
    src.append("    }")
    src.append(
        "    for (int b = 0; b < nb_; ++b) if (need[b]) ocp_jk_tab[b](q, qd, wk, kqb, kqdb);".replace("nb_", str(nb))
    )
    src.append("  }")
    src.append("}")
    # dispatch table must precede ocp_kinjac
    tab = (
        f"typedef void (*ocp_jk_fn)({SIG_K});\n"
        f"static const ocp_jk_fn ocp_jk_tab[{nb}] = {{{', '.join(f'ocp_jk_b{b}' for b in range(nb))}}};"
    )
    ki = [i for i, l in enumerate(src) if l.startswith("void ocp_kinjac(")][0]
    src.insert(ki, tab)
    files["ocp_main.c"] = "\n".join(src) + "\n"

    cdef = """
void ocp_tau(int n, const double *Q, const double *QD, const double *QDD, const double *W, double *TAU);
void ocp_pose(int n, const double *Q, double *OUT);
void ocp_taujac(int n, const double *Q, const double *QD, const double *QDD, const double *W,
                double *TAU, double *JQ, double *JQD, double *JQDD, double *JW,
                long ldq, long ldqd, long ldqdd, long ldw, double scale);
void ocp_kinjac(int n, const double *Q, const double *QD, int nsel, const int *sel, double *KIN,
                double *KQ, double *KQD);
"""
    meta = {
        "generator": GENERATOR_VERSION,
        "ndof": nd,
        "nwrench": nw,
        "body_names": mt.body_names,
        "loaded_bodies": mt.loaded,
        "patterns": {k: [list(map(int, v[0])), list(map(int, v[1]))] for k, v in patterns.items()},
        "ancestors": {bn: mt.anc[bn] for bn in mt.body_names},
        "cdef": cdef,
        "tape_nodes": len(t.ops),
        "n_tau_groups": len(tau_groups),
        "n_kin_groups": len(kin_files),
        "stmts_taujac": tau_cost,
        "stmts_kinjac": kin_cost,
    }
    return files, meta
