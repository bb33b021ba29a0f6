"""OpenSim (4.x Python bindings) as a reference for tests and benchmarks.  Optional."""

from __future__ import annotations

import numpy as np


def christoffel_velocity_terms(mass_matrix, q, qd, h=1e-5):
    """Velocity terms of the Lagrangian ½ q̇ᵀ M(q) q̇ from the mass matrix alone.

    ``c_i = Σ_jk (∂M_ij/∂q_k − ½ ∂M_jk/∂q_i) q̇_j q̇_k`` with ∂M/∂q by fourth-order central
    differences: a reference for the velocity terms of any holonomic tree that is independent
    of how the inverse dynamics computes them (e.g. from OpenSim's exact mass matrix).

    Parameters
    ----------
    mass_matrix : callable
        ``q (nd,) -> M (nd, nd)`` (kg·m², kg·m, kg).
    q, qd : ndarray, shape (nd,)
        Coordinates (rad, m) and their speeds (rad/s, m/s).
    h : float
        Difference step in q.

    Returns
    -------
    ndarray, shape (nd,)
        c (N·m, N).
    """
    q = np.asarray(q, float)
    qd = np.asarray(qd, float)
    nd = len(q)
    dM = np.zeros((nd, nd, nd))
    for k in range(nd):
        e = np.zeros(nd)
        e[k] = h
        dM[:, :, k] = (
            -mass_matrix(q + 2 * e) + 8 * mass_matrix(q + e) - 8 * mass_matrix(q - e) + mass_matrix(q - 2 * e)
        ) / (12 * h)
    return np.einsum("ijk,j,k->i", dM, qd, qd) - 0.5 * np.einsum("jki,j,k->i", dM, qd, qd)


class OpenSimOracle:
    """Skeleton-only OpenSim model (every force disabled), values mapped by coordinate name.

    prescribed: optional list of (body, force (3,) ground, point (3,) body frame,
    torque (3,) ground) constant PrescribedForces added to the model.
    dependent: the eliminated coordinates (:class:`ocpkit_osim.osim.CoupledCoordinate`, e.g.
    ``skeleton.model.dependent_coordinates``).  Their values, speeds and accelerations are set
    from the independent coordinates, and OpenSim's per-mobility results are projected onto the
    free coordinates: ``tau_i = tau_i + f'(q_i) tau_dep`` (virtual work), ``M = Φᵀ M Φ``.
    OpenSim's InverseDynamicsSolver ignores constraints, so this is the inverse dynamics of the
    eliminated system.
    """

    def __init__(self, path, coordinate_names, prescribed=(), dependent=()):
        import opensim as osim

        self.osim = osim
        m = self.model = osim.Model(str(path))
        for f in m.getForceSet():
            f.set_appliesForce(False)
        for k, (body, F, P, T) in enumerate(prescribed):
            pf = osim.PrescribedForce(f"ocp_pf{k}", m.getBodySet().get(body))
            pf.set_forceIsGlobal(True)
            pf.set_pointIsGlobal(False)
            pf.setForceFunctions(*[osim.Constant(float(x)) for x in F])
            pf.setPointFunctions(*[osim.Constant(float(x)) for x in P])
            pf.setTorqueFunctions(*[osim.Constant(float(x)) for x in T])
            m.addForce(pf)
        self.state = s = m.initSystem()
        cs = m.getCoordinateSet()
        names = list(coordinate_names)
        self.coords = [cs.get(nm) for nm in names]
        self.dep = [(cs.get(d.name), d.independent, d.function) for d in dependent]
        self.nu = s.getNU()
        # locate every coordinate's mobility index by probing speeds
        allc = self.coords + [c for c, _, _ in self.dep]
        idx = []
        for c in allc:
            for cc in allc:
                cc.setSpeedValue(s, 0.0)
            c.setSpeedValue(s, 1.0)
            u = np.array([s.getU().get(i) for i in range(self.nu)])
            idx.append(int(np.argmax(np.abs(u))))
            c.setSpeedValue(s, 0.0)
        self.uidx = idx[: len(self.coords)]
        self.dep_uidx = idx[len(self.coords) :]
        # independent coordinate of each dependent one: index among the free ones, or the
        # (locked) coordinate object
        self.dep_ind = [names.index(ind) if ind in names else cs.get(ind) for _, ind, _ in self.dep]
        self.solver = osim.InverseDynamicsSolver(m)

    def _dependent(self, q, qd, qdd=None):
        """[(index or None, value, speed, acceleration, f'(x))] of the dependent coordinates."""
        out = []
        for (c, _, f), ind in zip(self.dep, self.dep_ind):
            if isinstance(ind, int):
                x, xd = float(q[ind]), 0.0 if qd is None else float(qd[ind])
                xdd = 0.0 if qdd is None else float(qdd[ind])
                k = ind
            else:
                x, xd, xdd, k = ind.getValue(self.state), 0.0, 0.0, None
            d1, d2 = float(f.eval(x, 1)), float(f.eval(x, 2))
            out.append((k, float(f.eval(x)), d1 * xd, d2 * xd * xd + d1 * xdd, d1))
        return out

    def set_state(self, q, qd=None):
        s = self.state
        for i, c in enumerate(self.coords):
            c.setValue(s, float(q[i]), False)
            c.setSpeedValue(s, 0.0 if qd is None else float(qd[i]))
        for (c, _, _), (_, v, vd, _, _) in zip(self.dep, self._dependent(q, qd)):
            c.setValue(s, v, False)
            c.setSpeedValue(s, vd)
        self.model.realizeVelocity(s)

    def inverse_dynamics(self, q, qd, qdd):
        """OpenSim's generalised forces (ndof,) at (q, q̇, q̈) of the free coordinates."""
        self.set_state(q, qd)
        udot = self.osim.Vector(self.nu, 0.0)
        for i, k in enumerate(self.uidx):
            udot.set(k, float(qdd[i]))
        dep = self._dependent(q, qd, qdd)
        for k, (_, _, _, vdd, _) in zip(self.dep_uidx, dep):
            udot.set(k, vdd)
        tau = self.solver.solve(self.state, udot)
        out = np.array([tau.get(k) for k in self.uidx])
        for k, (i, _, _, _, d1) in zip(self.dep_uidx, dep):
            if i is not None:
                out[i] += d1 * tau.get(k)
        return out

    def _phi(self, q):
        """∂u_all/∂q̇ (nu, ndof): the mobilities' speeds per free-coordinate speed."""
        P = np.zeros((self.nu, len(self.coords)))
        P[self.uidx, np.arange(len(self.coords))] = 1.0
        for k, (i, _, _, _, d1) in zip(self.dep_uidx, self._dependent(q, None)):
            if i is not None:
                P[k, i] += d1
        return P

    def mass_matrix(self, q):
        """OpenSim's mass matrix projected onto the free coordinates, (ndof, ndof)."""
        self.set_state(q)
        self.model.realizeVelocity(self.state)
        M = self.osim.Matrix()
        self.model.getMatterSubsystem().calcM(self.state, M)
        Mf = np.array([[M.get(a, b) for b in range(self.nu)] for a in range(self.nu)])
        P = self._phi(q)
        return P.T @ Mf @ P

    def body_poses(self, q, bodies):
        self.set_state(q)
        self.model.realizePosition(self.state)
        out = {}
        bs = self.model.getBodySet()
        for b in bodies:
            T = bs.get(b).getTransformInGround(self.state)
            p = T.p()
            R = T.R()
            out[b] = (
                np.array([p.get(i) for i in range(3)]),
                np.array([[R.get(i, j) for j in range(3)] for i in range(3)]),
            )
        return out

    def marker_positions(self, q):
        self.set_state(q)
        self.model.realizePosition(self.state)
        out = {}
        ms = self.model.getMarkerSet()
        for i in range(ms.getSize()):
            mk = ms.get(i)
            p = mk.getLocationInGround(self.state)
            out[mk.getName()] = np.array([p.get(k) for k in range(3)])
        return out
