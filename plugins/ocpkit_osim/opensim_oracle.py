"""OpenSim (4.x Python bindings) as a reference for tests and benchmarks.  Optional."""
from __future__ import annotations

import numpy as np


class OpenSimOracle:
    """Skeleton-only OpenSim model (every force disabled), values mapped by coordinate name.

    prescribed: optional list of (body, force (3,) ground, point (3,) body frame,
    torque (3,) ground) constant PrescribedForces added to the model.
    """

    def __init__(self, path, coordinate_names, prescribed=()):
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
        self.coords = [cs.get(nm) for nm in coordinate_names]
        self.nu = s.getNU()
        # locate every coordinate's mobility index by probing speeds
        self.uidx = []
        for c in self.coords:
            for cc in self.coords:
                cc.setSpeedValue(s, 0.0)
            c.setSpeedValue(s, 1.0)
            u = np.array([s.getU().get(i) for i in range(self.nu)])
            self.uidx.append(int(np.argmax(np.abs(u))))
            c.setSpeedValue(s, 0.0)
        self.solver = osim.InverseDynamicsSolver(m)

    def set_state(self, q, qd=None):
        s = self.state
        for i, c in enumerate(self.coords):
            c.setValue(s, float(q[i]), False)
            c.setSpeedValue(s, 0.0 if qd is None else float(qd[i]))
        self.model.realizeVelocity(s)

    def inverse_dynamics(self, q, qd, qdd):
        self.set_state(q, qd)
        udot = self.osim.Vector(self.nu, 0.0)
        for i, k in enumerate(self.uidx):
            udot.set(k, float(qdd[i]))
        tau = self.solver.solve(self.state, udot)
        return np.array([tau.get(k) for k in self.uidx])

    def mass_matrix(self, q):
        self.set_state(q)
        self.model.realizeVelocity(self.state)
        M = self.osim.Matrix()
        self.model.getMatterSubsystem().calcM(self.state, M)
        ix = self.uidx
        return np.array([[M.get(a, b) for b in ix] for a in ix])

    def body_poses(self, q, bodies):
        self.set_state(q)
        self.model.realizePosition(self.state)
        out = {}
        bs = self.model.getBodySet()
        for b in bodies:
            T = bs.get(b).getTransformInGround(self.state)
            p = T.p()
            R = T.R()
            out[b] = (np.array([p.get(i) for i in range(3)]),
                      np.array([[R.get(i, j) for j in range(3)] for i in range(3)]))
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
