"""Skeleton: generated, compiled multibody dynamics of an OpenSim model (tree, no constraints)."""

from __future__ import annotations

import numpy as np

from .build import build, load
from .osim import OsimModel, read_osim


def _c2(a, n, m):
    a = np.ascontiguousarray(a, dtype=np.float64)
    if a.shape != (n, m):
        raise ValueError(f"expected shape ({n}, {m}), got {a.shape}")
    return a


class Skeleton:
    """Multibody dynamics of the skeleton of an .osim model (forces ignored).

    Generalised coordinates are the free (unlocked) coordinates in CoordinateSet order.
    """

    def __init__(self, model: OsimModel, libdir, meta, timings=None):
        self.model = model
        self.meta = meta
        self.libdir = libdir
        self.timings = timings or {}
        self._ffi, self._lib = load(libdir, meta)
        self.coordinate_names = [c.name for c in model.coordinates]
        self.ndof = len(self.coordinate_names)
        self.q_lower = np.array([c.range[0] for c in model.coordinates])
        self.q_upper = np.array([c.range[1] for c in model.coordinates])
        self.q_default = np.array([c.default_value for c in model.coordinates])
        self.body_names = list(meta["body_names"])
        self.loaded_bodies = list(meta["loaded_bodies"])
        self.nwrench = int(meta["nwrench"])
        self.gravity = np.array(model.gravity, float)
        self.total_mass = float(model.total_mass)
        self.id_pattern = {
            k: (np.array(v[0], dtype=np.intp), np.array(v[1], dtype=np.intp)) for k, v in meta["patterns"].items()
        }
        self._nnz = {k: len(v[0]) for k, v in self.id_pattern.items()}
        self._bidx = {b: i for i, b in enumerate(self.body_names)}
        self.markers = {mk.name: (mk.body, np.array(mk.location)) for mk in model.markers}

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_osim(cls, osim_model, loaded_bodies=(), cache_dir=None):
        """osim_model: an OsimModel (from read_osim) or a path to an .osim file."""
        if not isinstance(osim_model, OsimModel):
            osim_model = read_osim(osim_model)
        loaded_bodies = tuple(loaded_bodies)
        for b in loaded_bodies:
            if b not in [x.name for x in osim_model.bodies]:
                raise KeyError(f"loaded body '{b}' not in model")
        libdir, meta, timings = build(osim_model, loaded_bodies, cache_dir=cache_dir)
        return cls(osim_model, libdir, meta, timings)

    # ------------------------------------------------------------------ helpers
    def _ptr(self, a):
        return self._ffi.from_buffer("double[]", a)

    def _prep(self, q, qdot=None, qddot=None, wrench=None):
        q = np.asarray(q, dtype=np.float64)
        single = q.ndim == 1
        q2 = np.atleast_2d(q)
        n = q2.shape[0]
        nd = self.ndof
        out = [_c2(q2, n, nd)]
        for a in (qdot, qddot):
            if a is None:
                out.append(np.zeros((n, nd)))
            else:
                out.append(_c2(np.atleast_2d(a), n, nd))
        if wrench is None or self.nwrench == 0:
            out.append(np.zeros((n, max(self.nwrench, 1))))
        else:
            out.append(_c2(np.atleast_2d(wrench), n, self.nwrench))
        return single, n, out

    # ------------------------------------------------------------------ dynamics
    def inverse_dynamics(self, q, qdot, qddot, wrench=None):
        """tau = M(q) qdd + c(q, qd) - g(q) - Q_ext(wrench); (n, ndof) or (ndof,)."""
        single, n, (q, qd, qdd, w) = self._prep(q, qdot, qddot, wrench)
        tau = np.empty((n, self.ndof))
        self._lib.ocp_tau(n, self._ptr(q), self._ptr(qd), self._ptr(qdd), self._ptr(w), self._ptr(tau))
        return tau[0] if single else tau

    def inverse_dynamics_jacobian(self, q, qdot, qddot, wrench=None, out=None, scale: float = 1.0):
        """Returns (tau (n, ndof), {'q','qdot','qddot','wrench': values (n, nnz)}) with the
        sparsity patterns in self.id_pattern[key] = (rows, cols).

        ``out``, optional: a dict of the four value arrays to write into instead of new ones
        (2-D views (n, nnz) with contiguous rows, e.g. column blocks of one larger array); they
        are the arrays returned.  ``scale``: a factor applied to every Jacobian value (not to
        tau), e.g. −1/body weight for EOM rows; 1 gives the Jacobian itself."""
        single, n, (q, qd, qdd, w) = self._prep(q, qdot, qddot, wrench)
        tau = np.empty((n, self.ndof))
        keys = ("q", "qdot", "qddot", "wrench")
        if out is None:
            J = {k: np.empty((n, max(self._nnz[k], 1)))[:, : self._nnz[k]] for k in keys}
        else:
            J = {k: out[k] for k in keys}
            for k in keys:
                a = J[k]
                if a.shape != (n, self._nnz[k]) or a.dtype != np.float64 or (a.shape[1] > 1 and a.strides[1] != 8):
                    raise ValueError(f"out[{k!r}] must be float64 ({n}, {self._nnz[k]}) with contiguous rows")
        # views (row stride ≥ width): pass their first element and row stride; J keeps them alive
        ptr = [self._ffi.cast("double *", J[k].ctypes.data) for k in keys]
        self._lib.ocp_taujac(
            n,
            self._ptr(q),
            self._ptr(qd),
            self._ptr(qdd),
            self._ptr(w),
            self._ptr(tau),
            *ptr,
            *[J[k].strides[0] // 8 for k in keys],
            float(scale),
        )
        if single:
            return tau[0], {k: v[0] for k, v in J.items()}
        return tau, J

    def dense_jacobian(self, key, values):
        """Scatter Jacobian values (n, nnz) or (nnz,) of block `key` into dense arrays."""
        rows, cols = self.id_pattern[key]
        ncol = self.ndof if key != "wrench" else self.nwrench
        v = np.atleast_2d(values)
        D = np.zeros((v.shape[0], self.ndof, ncol))
        D[:, rows, cols] = v
        return D[0] if np.ndim(values) == 1 else D

    def mass_matrix(self, q):
        q = np.asarray(q, float)
        single = q.ndim == 1
        q2 = np.atleast_2d(q)
        z = np.zeros_like(q2)
        _, J = self.inverse_dynamics_jacobian(q2, z, z)
        M = self.dense_jacobian("qddot", J["qddot"])
        return M[0] if single else M

    # ------------------------------------------------------------------ kinematics
    def body_poses(self, q):
        """O (n, nb, 3) origins in ground, R (n, nb, 3, 3) with p_ground = O + R p_local."""
        q = _c2(np.atleast_2d(np.asarray(q, float)), np.atleast_2d(q).shape[0], self.ndof)
        n = q.shape[0]
        nb = len(self.body_names)
        out = np.empty((n, nb, 12))
        self._lib.ocp_pose(n, self._ptr(q), self._ptr(out))
        return out[:, :, :3].copy(), out[:, :, 3:].reshape(n, nb, 3, 3).copy()

    def forward_kinematics(self, q):
        """dict body name -> (origin (3,), rotation (3, 3)) for a single q (1-D)."""
        O, R = self.body_poses(np.asarray(q, float)[None, :])
        return {b: (O[0, i], R[0, i]) for i, b in enumerate(self.body_names)}

    def marker_positions(self, q):
        """dict marker name -> ground position(s) (n, 3) (or (3,) for 1-D q)."""
        single = np.ndim(q) == 1
        O, R = self.body_poses(q)
        out = {}
        for nm, (b, loc) in self.markers.items():
            if b == "ground":
                p = np.broadcast_to(loc, (O.shape[0], 3)).copy()
            else:
                i = self._bidx[b]
                p = O[:, i] + R[:, i] @ loc
            out[nm] = p[0] if single else p
        return out

    def body_kinematics_arrays(self, q, qdot, bodies, workspace: dict | None = None):
        """Ground kinematics of the requested bodies as three C-contiguous arrays.

        Parameters
        ----------
        q, qdot : ndarray, shape (n, ndof)
        bodies : list of str
        workspace : dict, optional
            Reuse the Jacobian arrays kept in this dict from an earlier call with the same
            ``n`` and bodies instead of allocating and zeroing new ones (the compiled code writes
            the same structural entries on every call; the others stay zero).  The arrays
            returned are then overwritten by the next call with the same workspace.

        Returns
        -------
        pose : ndarray, shape (n, k, 18)
            Per body ``[O (3), R (9, row-major), v_O (3), omega (3)]`` (m, –, m/s, rad/s).
        Kq : ndarray, shape (n, k, 18, ndof)
            ∂/∂q of ``[O, R, v_O, omega]`` (dense in ndof).
        Kqd : ndarray, shape (n, k, 6, ndof)
            ∂/∂q̇ of ``[v_O, omega]``.
        """
        _, n, (q, qd, _, _) = self._prep(q, qdot)
        nb, nd = len(self.body_names), self.ndof
        idx = [self._bidx[b] for b in bodies]
        k = len(idx)
        key = (n, tuple(idx))
        ws = workspace.get(key) if workspace is not None else None
        if ws is None:
            ws = (
                np.array(idx, dtype=np.intc),
                np.empty((n, nb, 18)),
                np.zeros((n, k, 18, nd)),
                np.zeros((n, k, 6, nd)),
            )
            if workspace is not None:
                workspace.clear()  # one size kept: the callbacks of one problem use one n
                workspace[key] = ws
        sel, kin, Kq, Kqd = ws
        self._lib.ocp_kinjac(
            n,
            self._ptr(q),
            self._ptr(qd),
            k,
            self._ffi.cast("int *", self._ffi.from_buffer(sel)),
            self._ptr(kin),
            self._ptr(Kq),
            self._ptr(Kqd),
        )
        return np.take(kin, idx, axis=1), Kq, Kqd

    @staticmethod
    def kinematics_dict(pose, Kq, Kqd):
        """The :meth:`body_kinematics` dict (views) of :meth:`body_kinematics_arrays` output."""
        n, k = pose.shape[:2]
        nd = Kq.shape[-1]
        return {
            "O": pose[:, :, 0:3],
            "R": pose[:, :, 3:12].reshape(n, k, 3, 3),
            "v_O": pose[:, :, 12:15],
            "omega": pose[:, :, 15:18],
            "dO_dq": Kq[:, :, 0:3],
            "dR_dq": Kq[:, :, 3:12].reshape(n, k, 3, 3, nd),
            "dvO_dq": Kq[:, :, 12:15],
            "domega_dq": Kq[:, :, 15:18],
            "dvO_dqdot": Kqd[:, :, 0:3],
            "domega_dqdot": Kqd[:, :, 3:6],
        }

    def body_kinematics(self, q, qdot, bodies):
        """Ground kinematics of the requested bodies and their Jacobians (dense in ndof).

        Returns dict with O (n,k,3), R (n,k,3,3), v_O (n,k,3), omega (n,k,3),
        dO_dq (n,k,3,ndof), dR_dq (n,k,3,3,ndof), dvO_dq, dvO_dqdot, domega_dq,
        domega_dqdot (n,k,3,ndof)."""
        return self.kinematics_dict(*self.body_kinematics_arrays(q, qdot, bodies))

    @property
    def dependent_coordinate_names(self):
        """Names of the coordinates eliminated by CoordinateCouplerConstraints (not states)."""
        return [d.name for d in self.model.dependent_coordinates]

    def dependent_coordinate_values(self, q, qdot=None):
        """Values (and speeds) of the eliminated coordinates, e.g. to write a motion for OpenSim.

        Parameters
        ----------
        q : ndarray, shape (n, ndof) or (ndof,)
            Free coordinates (rad, m).
        qdot : ndarray, optional, same shape as q
            Their speeds.

        Returns
        -------
        dict
            name -> value (n,) (or float for 1-D q); with ``qdot``, name -> (value, speed).
        """
        q = np.asarray(q, float)
        single = q.ndim == 1
        q2 = np.atleast_2d(q)
        qd2 = None if qdot is None else np.atleast_2d(np.asarray(qdot, float))
        idx = {n: i for i, n in enumerate(self.coordinate_names)}
        locked = {c.name: c.default_value for c in self.model.locked_coordinates}
        out = {}
        for d in self.model.dependent_coordinates:
            if d.independent in idx:
                x = q2[:, idx[d.independent]]
                xd = None if qd2 is None else qd2[:, idx[d.independent]]
            else:
                x = np.full(q2.shape[0], float(locked[d.independent]))
                xd = None if qd2 is None else np.zeros(q2.shape[0])
            v = d.function.eval(x)
            r = v if xd is None else (v, d.function.eval(x, 1) * xd)
            if single:
                r = float(r[0]) if xd is None else (float(r[0][0]), float(r[1][0]))
            out[d.name] = r
        return out

    def ancestor_dofs(self, body):
        """Sorted dof indices that can move `body` (support of its kinematic Jacobians)."""
        return list(self.meta["ancestors"][body])

    # ------------------------------------------------------------------ export
    def to_osim(self, path):
        """Write an OpenSim model of exactly this skeleton (overrides applied, forces removed)."""
        self.model.write_skeleton_osim(path)
