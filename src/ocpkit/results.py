"""Solver results: JSON (metadata, figures) + NPZ (trajectories), written atomically.

Never pickle: arrays go to ``trajectories.npz`` saved with ``allow_pickle=False``; everything
else to ``result.json``.  Each file is written to a temporary file in the target folder and
renamed into place, so a reader never sees a half-written file.
"""
from __future__ import annotations

import contextlib
import json
import os
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .errors import ResultError

RESULT_JSON = "result.json"
RESULT_NPZ = "trajectories.npz"


def atomic_write_bytes(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically (temp file in the same folder + rename; mode 644,
    as :func:`atomic_path`, not the temp file's 600)."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


@contextlib.contextmanager
def atomic_path(path: Path, suffix: str = ""):
    """Yield a temporary path beside ``path``; on success it is renamed to ``path`` (mode 644),
    on failure removed. For writers that want a file name (matplotlib, animation writers)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=suffix or path.suffix, dir=path.parent)
    os.close(fd)
    try:
        yield tmp
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def ensure_writable_dir(path: Path) -> Path:
    """Create ``path`` if needed and check that files can be written there (one-line error)."""
    path = Path(path)
    try:
        path.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=".probe.", dir=path)
        os.close(fd)
        os.unlink(tmp)
    except OSError as e:
        raise ResultError(f"output folder {path}: not writable ({e.strerror or e})") from None
    return path


@dataclass
class Result:
    """Outcome of one solve.

    Attributes
    ----------
    status : int
        IPOPT status (0 = solved, 1 = solved to acceptable level, others = failure).
    message : str
    success : bool
    iterations : int
    objective : float
    terms : dict str → dict(weight, value, weighted)
    constraint_violation : float
    wall_time, cpu_time, callback_time : float
        Seconds; ``callback_time`` is time inside ocpkit's callbacks (the rest is IPOPT).
    x : ndarray (n_nodes, nx)
    u : ndarray (n_nodes, nu)
    xdot : ndarray (n_nodes, nx)
    params : dict str → float
        ``duration`` and the task parameters.
    state_names, control_names : list of str
    z : ndarray (n,)
        The NLP vector (for an exact restart).
    extra : dict
        Task-specific figures (e.g. tracking RMSE).
    task_spec : dict
        The resolved task the result was solved from (:func:`ocpkit.task.task_spec`: model
        and options, transcription, objectives, constraints, bounds, solver options, initial
        guess); empty for a result not solved from a task.
    points : dict or None
        For transcriptions with interior points (Hermite–Simpson, Radau): the trajectories at
        every point, ``{"tau": (n_points,), "x": (n_points, nx), "u": (n_points, nu),
        "xdot": (n_points, nx)}`` with τ the normalised time (t = τ·T); None otherwise.
    """

    status: int
    message: str
    iterations: int
    objective: float
    terms: dict
    constraint_violation: float
    wall_time: float
    cpu_time: float
    callback_time: float
    x: np.ndarray
    u: np.ndarray
    xdot: np.ndarray
    params: dict
    state_names: list
    control_names: list
    z: np.ndarray
    task: str = ""
    model: str = ""
    transcription: str = ""
    extra: dict = field(default_factory=dict)
    task_spec: dict = field(default_factory=dict)
    points: dict | None = None

    @property
    def success(self) -> bool:
        return self.status in (0, 1)

    @property
    def n_nodes(self) -> int:
        return int(self.x.shape[0])

    def time(self) -> np.ndarray:
        """Node times (s), shape (n_nodes,)."""
        T = self.params.get("duration", 0.0)
        n = self.n_nodes
        return np.linspace(0.0, T, n) if n > 1 else np.zeros(1)

    def point_times(self) -> np.ndarray:
        """Times (s) of every point, shape (n_points,) (the node times without interior points)."""
        if self.points is None:
            return self.time()
        return np.asarray(self.points["tau"], float) * self.params.get("duration", 0.0)

    def state(self, name: str) -> np.ndarray:
        """Trajectory of one state by name, shape (n_nodes,)."""
        try:
            return self.x[:, self.state_names.index(name)]
        except ValueError:
            raise KeyError(f"result has no state {name!r}") from None

    def control(self, name: str) -> np.ndarray:
        try:
            return self.u[:, self.control_names.index(name)]
        except ValueError:
            raise KeyError(f"result has no control {name!r}") from None

    def summary(self) -> dict[str, Any]:
        return {
            "task": self.task, "model": self.model, "transcription": self.transcription,
            "status": self.status, "message": self.message, "success": self.success,
            "iterations": self.iterations, "objective": self.objective, "terms": self.terms,
            "constraint_violation": self.constraint_violation, "wall_time": self.wall_time,
            "cpu_time": self.cpu_time, "callback_time": self.callback_time,
            "ipopt_time": max(self.wall_time - self.callback_time, 0.0),
            "n_nodes": self.n_nodes, "params": self.params,
            "state_names": self.state_names, "control_names": self.control_names, "extra": self.extra,
            "task_spec": self.task_spec,
        }

    def save(self, folder: str | Path) -> Path:
        """Write ``result.json`` and ``trajectories.npz`` into ``folder`` atomically."""
        folder = ensure_writable_dir(Path(folder))
        import io
        buf = io.BytesIO()
        pts = {}
        if self.points is not None:
            pts = {f"point_{k}": np.asarray(v, float) for k, v in self.points.items()}
            pts["point_time"] = self.point_times()
        np.savez(buf, x=self.x, u=self.u, xdot=self.xdot, z=self.z, time=self.time(), **pts)
        atomic_write_bytes(folder / RESULT_NPZ, buf.getvalue())
        atomic_write_bytes(folder / RESULT_JSON, (json.dumps(_jsonable(self.summary()), indent=1) + "\n").encode())
        return folder

    @classmethod
    def load(cls, folder: str | Path) -> "Result":
        """Read a result folder written by :meth:`save`."""
        folder = Path(folder)
        jp, npz = folder / RESULT_JSON, folder / RESULT_NPZ
        try:
            meta = json.loads(jp.read_text())
        except FileNotFoundError:
            raise ResultError(f"{jp}: no such result file") from None
        except json.JSONDecodeError as e:
            raise ResultError(f"{jp}: not valid JSON ({e.msg}, line {e.lineno})") from None
        try:
            with np.load(npz, allow_pickle=False) as arr:
                x, u, xdot, z = arr["x"], arr["u"], arr["xdot"], arr["z"]
                points = ({k: arr[f"point_{k}"] for k in ("tau", "x", "u", "xdot") if f"point_{k}" in arr.files}
                          if "point_tau" in arr.files else None)
        except FileNotFoundError:
            raise ResultError(f"{npz}: no such file") from None
        except KeyError as e:
            raise ResultError(f"{npz}: missing array {e}") from None
        try:
            return cls(status=meta["status"], message=meta["message"], iterations=meta["iterations"],
                       objective=meta["objective"], terms=meta["terms"],
                       constraint_violation=meta["constraint_violation"], wall_time=meta["wall_time"],
                       cpu_time=meta["cpu_time"], callback_time=meta["callback_time"], x=x, u=u, xdot=xdot,
                       params=meta["params"], state_names=meta["state_names"],
                       control_names=meta["control_names"], z=z, task=meta.get("task", ""),
                       model=meta.get("model", ""), transcription=meta.get("transcription", ""),
                       extra=meta.get("extra", {}), task_spec=meta.get("task_spec") or {}, points=points)
        except KeyError as e:
            raise ResultError(f"{jp}: missing field {e}") from None


def _jsonable(o: Any) -> Any:
    if isinstance(o, dict):
        return {str(k): _jsonable(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_jsonable(v) for v in o]
    if isinstance(o, np.ndarray):
        return _jsonable(o.tolist())
    if isinstance(o, (np.floating,)):
        o = float(o)
    if isinstance(o, (np.integer,)):
        return int(o)
    if isinstance(o, float) and not np.isfinite(o):
        return None if np.isnan(o) else ("inf" if o > 0 else "-inf")
    return o
