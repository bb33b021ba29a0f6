"""Tracking data: readers, preprocessing and OpenSim storage I/O (numpy only).

Two sources of tracking data are supported:

* the tidy CSV files of the runMaD data set (columns ``type,name,unit,sample,mean,var``;
  spec ``runmad_spec.md`` §8), read by :func:`read_tracking_csv` into :class:`TrackingData`;
* OpenSim storage tables (``.sto`` / ``.mot``), read by :func:`read_storage` into a
  :class:`Table` and converted with :func:`to_tracking`; written with :func:`write_storage`
  (alias :func:`write_mot`).

Preprocessing (spec §8.2) is provided by :meth:`TrackingData.resample` and
:meth:`TrackingData.apply_variance_floor`; both return new objects and never modify
their input.

Units are normalised when reading: ``deg`` becomes ``rad`` (mean * k, var * k**2 with
k = pi/180), ``mm`` becomes ``m``; spellings are canonicalised (``Nm``/``N*m`` -> ``N m``,
``BW*m`` -> ``BW m``).

Every problem in an input file raises :class:`DataError` with a one-line message that names
the file and the row/column/variable and the offending value.
"""

from __future__ import annotations

import csv
import math
import os
import re
import tempfile
from dataclasses import dataclass, field
from typing import Iterable, Mapping, Sequence

import numpy as np

from .errors import OcpkitError

__all__ = [
    "DataError",
    "Variable",
    "Scalar",
    "TrackingData",
    "Table",
    "DEFAULT_MIN_VAR",
    "SERIES_TYPES",
    "SCALAR_TYPES",
    "read_tracking_csv",
    "read_storage",
    "to_tracking",
    "write_storage",
    "write_mot",
    "coordinate_name",
]


class DataError(OcpkitError, ValueError):
    """Invalid tracking/storage data. The message is a single line naming the file and the
    offending row, column or variable and the bad value. (Also an :class:`OcpkitError`, so
    the CLI reports it like other user-facing errors.)"""

    def __init__(self, message: str):
        super().__init__(" ".join(str(message).split()))


def _err(path, what: str) -> DataError:
    return DataError(f"{os.path.basename(str(path)) if path else '<data>'}: {what}")


def _not_utf8(exc: UnicodeDecodeError) -> str:
    return f"not UTF-8 text (byte {exc.object[exc.start:exc.start + 1]!r} at offset {exc.start})"


def _short(value) -> str:
    """repr of a bad value, single line and bounded in length."""
    s = repr(value)
    s = " ".join(s.split())
    return s if len(s) <= 60 else s[:57] + "..."


# ----------------------------------------------------------------------------------------
# data classes
# ----------------------------------------------------------------------------------------

@dataclass(frozen=True)
class Variable:
    """One time series: mean and across-trial variance, both shape (n_samples,)."""

    type: str
    name: str
    unit: str
    mean: np.ndarray
    var: np.ndarray


@dataclass(frozen=True)
class Scalar:
    """A scalar row (sample 0 only), e.g. speed x, duration, circularSegment radius."""

    unit: str
    mean: float
    var: float


#: Types that are time series in the runMaD files (and that `resample` interpolates).
SERIES_TYPES = ("angle", "translation", "moment", "GRF", "CoP", "GRM",
                "acc", "gyro", "marker", "time")
#: Types that are scalars (only sample 0) in the runMaD files.
SCALAR_TYPES = ("speed", "traveledSpeed", "duration", "circularSegment")

#: Default minimum variance per type for :meth:`TrackingData.apply_variance_floor`
#: (BioMAC ``correctVariance.m``): angle (2 deg)^2 = (2*pi/180)^2 rad^2 = 1.2185e-3,
#: translation 1e-3 m^2, GRF 4e-4 BW^2, speed 1e-4 (m/s)^2, duration 1e-4 s^2.
#: CoP and every other type (moment, GRM, traveledSpeed, circularSegment, ...) use 0,
#: which means *no floor at all* (the toolbox uses percentage 0 for CoP and skips
#: types it has no minVar for) -- the variance is left untouched.
DEFAULT_MIN_VAR: dict[str, float] = {
    "angle": (2.0 * math.pi / 180.0) ** 2,
    "translation": 1e-3,
    "GRF": 4e-4,
    "speed": 1e-4,
    "duration": 1e-4,
    "CoP": 0.0,
}

_DEG = math.pi / 180.0

# unit spelling -> (canonical unit, factor to canonical)
_UNITS: dict[str, tuple[str, float]] = {
    "rad": ("rad", 1.0),
    "deg": ("rad", _DEG),
    "m": ("m", 1.0),
    "mm": ("m", 1e-3),
    "N m": ("N m", 1.0),
    "Nm": ("N m", 1.0),
    "N*m": ("N m", 1.0),
    "N·m": ("N m", 1.0),
    "N": ("N", 1.0),
    "BW": ("BW", 1.0),
    "BW m": ("BW m", 1.0),
    "BW*m": ("BW m", 1.0),
    "BWm": ("BW m", 1.0),
    "BW·m": ("BW m", 1.0),
    "m/s": ("m/s", 1.0),
    "s": ("s", 1.0),
}


@dataclass(frozen=True)
class TrackingData:
    """Tracking data of one movement cycle.

    ``variables``: (type, name) -> :class:`Variable` for time series (all of length
    ``n_samples``; sample k is at time k/n_samples of the cycle, end point excluded).
    ``scalars``: (type, name) -> :class:`Scalar` (e.g. ``("speed", "x")``,
    ``("duration", "")``, ``("circularSegment", "radius")``).
    """

    path: str
    variables: Mapping[tuple[str, str], Variable]
    scalars: Mapping[tuple[str, str], Scalar]
    n_samples: int

    # -- access ---------------------------------------------------------------------------
    def _fail(self, what: str) -> DataError:
        return _err(self.path, what)

    def types(self) -> list[str]:
        """Types present (series first, then scalars), in file order."""
        out: list[str] = []
        for t, _ in list(self.variables) + list(self.scalars):
            if t not in out:
                out.append(t)
        return out

    def names(self, type: str) -> list[str]:
        """Names of the variables (or scalars) of one type, in file order."""
        return [n for (t, n) in list(self.variables) + list(self.scalars) if t == type]

    def get(self, type: str, name: str | None = None) -> Variable | Scalar:
        """The :class:`Variable` or :class:`Scalar` (type, name). ``name=None`` is allowed
        when the type has exactly one entry (e.g. ``get("duration")``)."""
        if name is None:
            keys = [k for k in list(self.variables) + list(self.scalars) if k[0] == type]
            if len(keys) == 1:
                name = keys[0][1]
            else:
                raise self._fail(f"variable {type}/<any>: type has {len(keys)} entries, "
                                 f"give a name")
        key = (type, name)
        if key in self.variables:
            return self.variables[key]
        if key in self.scalars:
            return self.scalars[key]
        raise self._fail(f"variable {type}/{name}: not found")

    def series(self, names: str | Sequence[str], type: str | None = None
               ) -> tuple[np.ndarray, np.ndarray]:
        """Stack time series: returns ``(mean, var)``, each shape (n_samples, len(names)).

        With ``type=None`` each name must occur in exactly one series type (angle and
        moment share names, so give the type for those)."""
        if isinstance(names, str):
            names = [names]
        means, vars_ = [], []
        for nm in names:
            if type is not None:
                key = (type, nm)
                if key not in self.variables:
                    raise self._fail(f"variable {type}/{nm}: not found")
            else:
                hits = [k for k in self.variables if k[1] == nm]
                if not hits:
                    raise self._fail(f"variable {nm}: not found in any series type")
                if len(hits) > 1:
                    raise self._fail(f"variable {nm}: ambiguous, occurs in types "
                                     f"{'/'.join(k[0] for k in hits)}; give type=")
                key = hits[0]
            v = self.variables[key]
            means.append(v.mean)
            vars_.append(v.var)
        n = self.n_samples
        if not means:
            return np.zeros((n, 0)), np.zeros((n, 0))
        return np.column_stack(means), np.column_stack(vars_)

    def times(self, duration: float | None = None) -> np.ndarray:
        """Sample times k/n_samples (k = 0..n-1), scaled by ``duration`` if given."""
        t = np.arange(self.n_samples) / self.n_samples
        return t if duration is None else t * duration

    # -- preprocessing (spec §8.2) --------------------------------------------------------
    def resample(self, n_nodes: int) -> "TrackingData":
        """Linear interpolation (with linear extrapolation) of mean and var of every time
        series from t_in = k/n_samples to t_out = i/n_nodes. Scalars are copied. For
        150 -> 50 this is exactly every third sample. A variance that becomes negative by
        extrapolation is clipped at 0."""
        n_nodes = int(n_nodes)
        if n_nodes < 1:
            raise self._fail(f"resample: n_nodes must be >= 1, got {n_nodes}")
        n = self.n_samples
        t_in = np.arange(n) / n
        t_out = np.arange(n_nodes) / n_nodes
        new = {}
        for key, v in self.variables.items():
            new[key] = Variable(v.type, v.name, v.unit,
                                _interp_extrap(t_out, t_in, v.mean),
                                np.maximum(_interp_extrap(t_out, t_in, v.var), 0.0))
        return TrackingData(self.path, new, dict(self.scalars), n_nodes)

    def apply_variance_floor(self, min_var: float | Mapping[str, float] | None = None
                             ) -> "TrackingData":
        """Variance floor of spec §8.2 step 2 (BioMAC ``correctVariance``), per variable:
        m = mean over time of var; if m < 0.1*minVar then m = minVar; every var entry
        below 0.1*m is raised to 0.1*m. Scalars are treated as length-1 series.

        ``min_var``: None -> :data:`DEFAULT_MIN_VAR`; a dict -> overrides for the given
        types on top of the defaults; a number -> that minVar for every type. A minVar of
        0 (CoP, moment, GRM, ... by default) leaves the variable untouched."""
        if min_var is None:
            table: dict[str, float] | float = dict(DEFAULT_MIN_VAR)
        elif isinstance(min_var, Mapping):
            table = dict(DEFAULT_MIN_VAR)
            table.update({k: float(v) for k, v in min_var.items()})
        else:
            table = float(min_var)

        def mv(t: str) -> float:
            return table if isinstance(table, float) else table.get(t, 0.0)

        new_vars = {}
        for key, v in self.variables.items():
            new_vars[key] = Variable(v.type, v.name, v.unit, v.mean.copy(),
                                     _floor(v.var, mv(v.type)))
        new_sc = {}
        for key, s in self.scalars.items():
            fv = float(_floor(np.array([s.var]), mv(key[0]))[0])
            new_sc[key] = Scalar(s.unit, s.mean, fv)
        return TrackingData(self.path, new_vars, new_sc, self.n_samples)


def _interp_extrap(x: np.ndarray, xp: np.ndarray, fp: np.ndarray) -> np.ndarray:
    """np.interp with linear extrapolation beyond both ends (MATLAB interp1 'extrap')."""
    fp = np.asarray(fp, dtype=float)
    if len(xp) == 1:
        return np.full(len(x), fp[0])
    y = np.interp(x, xp, fp)
    lo = x < xp[0]
    hi = x > xp[-1]
    if lo.any():
        y[lo] = fp[0] + (x[lo] - xp[0]) * (fp[1] - fp[0]) / (xp[1] - xp[0])
    if hi.any():
        y[hi] = fp[-1] + (x[hi] - xp[-1]) * (fp[-1] - fp[-2]) / (xp[-1] - xp[-2])
    return y


def _floor(var: np.ndarray, min_var: float, percentage: float = 0.1) -> np.ndarray:
    var = np.array(var, dtype=float, copy=True)
    if min_var <= 0.0 or var.size == 0:
        return var
    m = float(np.mean(var))
    if m < percentage * min_var:
        m = min_var
    lim = percentage * m
    var[var < lim] = lim
    return var


# ----------------------------------------------------------------------------------------
# CSV reader
# ----------------------------------------------------------------------------------------

_CSV_COLUMNS = ("type", "name", "unit", "sample", "mean", "var")


def _finite(path, row_no: int, label: str, col: str, text: str) -> float:
    try:
        x = float(text)
    except (TypeError, ValueError):
        raise _err(path, f"row {row_no} variable {label}: {col} is not a number: "
                         f"{_short(text)}") from None
    if math.isnan(x):
        raise _err(path, f"row {row_no} variable {label}: {col} is NaN")
    if math.isinf(x):
        raise _err(path, f"row {row_no} variable {label}: {col} is infinite ({text.strip()})")
    return x


def read_tracking_csv(path: str | os.PathLike) -> TrackingData:
    """Read a runMaD tracking CSV (``type,name,unit,sample,mean,var``).

    Rows of the scalar types (speed, traveledSpeed, duration, circularSegment, or any
    other type all of whose rows are sample 0 and which is not a known series type) become
    :class:`Scalar`; everything else becomes :class:`Variable` time series, which must all
    have the same number of samples 0..n-1 without gaps or duplicates."""
    path = os.fspath(path)
    try:
        with open(path, "rb") as bf:
            bf.read().decode("utf-8-sig")
        fh = open(path, newline="", encoding="utf-8-sig")
    except UnicodeDecodeError as exc:
        raise _err(path, _not_utf8(exc)) from None
    except OSError as exc:
        raise _err(path, f"cannot open file ({exc.strerror})") from None
    with fh:
        reader = csv.reader(fh)
        try:
            header = next(reader)
        except StopIteration:
            raise _err(path, "file is empty (no header row)") from None
        header = [h.strip() for h in header]
        missing = [c for c in _CSV_COLUMNS if c not in header]
        if missing:
            raise _err(path, f"missing column(s) {', '.join(missing)} "
                             f"(header: {','.join(header)})")
        idx = {c: header.index(c) for c in _CSV_COLUMNS}
        ncol = len(header)

        # (type, name) -> {"unit": str, "samples": {k: (mean, var)}, "row": first row}
        raw: dict[tuple[str, str], dict] = {}
        for row in reader:
            row_no = reader.line_num  # physical line of the row's end (header = line 1)
            if not row or all(not c.strip() for c in row):
                continue
            if len(row) < ncol:
                raise _err(path, f"row {row_no}: {len(row)} fields, expected {ncol}")
            typ = row[idx["type"]].strip()
            name = row[idx["name"]].strip()
            label = f"{typ}/{name}"
            if not typ:
                raise _err(path, f"row {row_no}: empty type")
            unit_txt = row[idx["unit"]].strip()
            if unit_txt not in _UNITS:
                raise _err(path, f"row {row_no} variable {label}: unknown unit "
                                 f"{_short(unit_txt)}")
            s_txt = row[idx["sample"]].strip()
            try:
                s_f = float(s_txt)
                if not s_f.is_integer() or s_f < 0:
                    raise ValueError
                sample = int(s_f)
            except (ValueError, OverflowError):
                raise _err(path, f"row {row_no} variable {label}: sample is not a "
                                 f"non-negative integer: {_short(s_txt)}") from None
            slabel = f"{label} sample {sample}"
            mean = _finite(path, row_no, slabel, "mean", row[idx["mean"]])
            var = _finite(path, row_no, slabel, "var", row[idx["var"]])
            if var < 0:
                raise _err(path, f"row {row_no} variable {label} sample {sample}: "
                                 f"negative variance {var!r}")
            canon, k = _UNITS[unit_txt]
            mean *= k
            var *= k * k
            ent = raw.setdefault((typ, name), {"unit": unit_txt, "canon": canon,
                                               "samples": {}, "row": row_no})
            if ent["canon"] != canon:
                raise _err(path, f"row {row_no} variable {label}: unit {_short(unit_txt)} "
                                 f"differs from {_short(ent['unit'])} of row {ent['row']}")
            if sample in ent["samples"]:
                raise _err(path, f"row {row_no} variable {label}: duplicate sample {sample}")
            ent["samples"][sample] = (mean, var)

    if not raw:
        raise _err(path, "no data rows")

    # classify types
    by_type: dict[str, list[tuple[str, str]]] = {}
    for key in raw:
        by_type.setdefault(key[0], []).append(key)
    scalar_types = set()
    for typ, keys in by_type.items():
        only0 = all(set(raw[k]["samples"]) == {0} for k in keys)
        if typ in SCALAR_TYPES:
            if not only0:
                bad = next(k for k in keys if set(raw[k]["samples"]) != {0})
                extra = sorted(set(raw[bad]["samples"]) - {0})
                raise _err(path, f"variable {typ}/{bad[1]}: scalar type has sample(s) "
                                 f"{_short(extra[:5])}, expected only sample 0")
            scalar_types.add(typ)
        elif only0 and typ not in SERIES_TYPES:
            scalar_types.add(typ)

    variables: dict[tuple[str, str], Variable] = {}
    scalars: dict[tuple[str, str], Scalar] = {}
    n_ref: int | None = None
    ref_key = None
    for key, ent in raw.items():
        typ, name = key
        if typ in scalar_types:
            m, v = ent["samples"][0]
            scalars[key] = Scalar(ent["canon"], m, v)
            continue
        samples = ent["samples"]
        n = max(samples) + 1
        if len(samples) != n:
            gap = next(k for k in range(n) if k not in samples)
            raise _err(path, f"variable {typ}/{name}: gap in sample indices, sample {gap} "
                             f"missing (max sample {n - 1})")
        if n_ref is None:
            n_ref, ref_key = n, key
        elif n != n_ref:
            raise _err(path, f"variable {typ}/{name}: {n} samples, but "
                             f"{ref_key[0]}/{ref_key[1]} has {n_ref}")
        arr = np.array([samples[k] for k in range(n)], dtype=float)
        variables[key] = Variable(typ, name, ent["canon"], arr[:, 0].copy(), arr[:, 1].copy())

    return TrackingData(path, variables, scalars, int(n_ref or 0))


# ----------------------------------------------------------------------------------------
# OpenSim storage files
# ----------------------------------------------------------------------------------------

@dataclass(frozen=True)
class Table:
    """An OpenSim storage table: ``time`` (n,), ``columns`` name -> (n,) in file order
    (names exactly as in the file), ``in_degrees`` and the header ``metadata``
    (key -> value strings; a leading line without '=' is stored under "name")."""

    time: np.ndarray
    columns: dict[str, np.ndarray]
    in_degrees: bool
    metadata: dict[str, str] = field(default_factory=dict)
    path: str = ""

    @property
    def n_rows(self) -> int:
        return len(self.time)

    def column(self, name: str) -> np.ndarray:
        """Column by exact label or by coordinate name (``hip_flexion_r`` finds
        ``/jointset/hip_r/hip_flexion_r/value``)."""
        if name in self.columns:
            return self.columns[name]
        hits = [c for c in self.columns if coordinate_name(c) == name]
        if len(hits) == 1:
            return self.columns[hits[0]]
        if len(hits) > 1:
            raise _err(self.path, f"column {name}: ambiguous ({', '.join(hits)})")
        raise _err(self.path, f"column {name}: not found")


def coordinate_name(label: str) -> str:
    """Map an OpenSim column label to a short name: ``/jointset/hip_r/hip_flexion_r/value``
    -> ``hip_flexion_r``; ``/jointset/hip_r/hip_flexion_r/speed`` -> ``hip_flexion_r_speed``;
    other paths -> their last component (``/forceset/soleus_r/activation`` ->
    ``soleus_r_activation``); plain labels unchanged."""
    if "/" not in label:
        return label
    parts = [p for p in label.split("/") if p]
    if not parts:
        return label
    if len(parts) >= 2 and parts[-1] == "value":
        return parts[-2]
    if len(parts) >= 2:
        return f"{parts[-2]}_{parts[-1]}"
    return parts[-1]


def _parse_bool(path, key: str, text: str) -> bool:
    t = text.strip().lower()
    if t in ("yes", "true", "1"):
        return True
    if t in ("no", "false", "0"):
        return False
    raise _err(path, f"header {key}: not yes/no: {_short(text)}")


def read_storage(path: str | os.PathLike) -> Table:
    """Read an OpenSim ``.sto``/``.mot`` table (header lines up to ``endheader``, then a
    tab/whitespace separated label row containing ``time`` and numeric rows)."""
    path = os.fspath(path)
    try:
        with open(path, encoding="utf-8-sig") as fh:
            lines = fh.read().splitlines()
    except UnicodeDecodeError as exc:
        raise _err(path, _not_utf8(exc)) from None
    except OSError as exc:
        raise _err(path, f"cannot open file ({exc.strerror})") from None

    metadata: dict[str, str] = {}
    end = None
    for i, line in enumerate(lines):
        s = line.strip()
        if s.lower() == "endheader":
            end = i
            break
        if not s:
            continue
        if "=" in s:
            k, v = s.split("=", 1)
            metadata[k.strip()] = v.strip()
        elif i == 0:
            metadata["name"] = s
        else:
            metadata.setdefault("comments", "")
            metadata["comments"] = (metadata["comments"] + " " + s).strip()
    if end is None:
        raise _err(path, "header: no 'endheader' line")
    in_degrees = _parse_bool(path, "inDegrees", metadata.get("inDegrees", "no"))

    body = [(i, ln) for i, ln in enumerate(lines[end + 1:], start=end + 2) if ln.strip()]
    if not body:
        raise _err(path, "no column label row after endheader")
    label_line_no, label_line = body[0]
    labels = (label_line.rstrip("\r\n").strip("\t ").split("\t") if "\t" in label_line
              else label_line.split())
    labels = [c.strip() for c in labels]
    if "time" not in labels:
        raise _err(path, f"line {label_line_no}: no 'time' column (labels: "
                         f"{_short(labels[:5])})")
    seen = set()
    for c in labels:
        if not c:
            raise _err(path, f"line {label_line_no}: empty column label")
        if c in seen:
            raise _err(path, f"column {c}: duplicate label")
        seen.add(c)
    ncol = len(labels)

    data = np.empty((len(body) - 1, ncol))
    for r, (line_no, ln) in enumerate(body[1:]):
        fields = ln.split()
        if len(fields) != ncol:
            raise _err(path, f"line {line_no}: {len(fields)} values, expected {ncol}")
        for c, f in enumerate(fields):
            try:
                x = float(f)
            except ValueError:
                raise _err(path, f"line {line_no} column {labels[c]}: not a number: "
                                 f"{_short(f)}") from None
            if not math.isfinite(x):
                raise _err(path, f"line {line_no} column {labels[c]}: non-finite value {f}")
            data[r, c] = x

    if "nRows" in metadata:
        try:
            nr = int(metadata["nRows"])
        except ValueError:
            raise _err(path, f"header nRows: not an integer: {_short(metadata['nRows'])}") from None
        if nr != data.shape[0]:
            raise _err(path, f"header nRows={nr} but {data.shape[0]} data rows")
    if "nColumns" in metadata:
        try:
            nc = int(metadata["nColumns"])
        except ValueError:
            raise _err(path, f"header nColumns: not an integer: "
                             f"{_short(metadata['nColumns'])}") from None
        if nc != ncol:
            raise _err(path, f"header nColumns={nc} but {ncol} column labels")

    if data.shape[0] == 0:
        raise _err(path, "no data rows (header and column labels only)")
    ti = labels.index("time")
    time = data[:, ti].copy()
    if len(time) > 1 and np.any(np.diff(time) < 0):
        k = int(np.argmax(np.diff(time) < 0)) + 1
        raise _err(path, f"column time: decreasing at data row {k + 1} ({time[k]!r} < "
                         f"{time[k - 1]!r})")
    columns = {lab: data[:, c].copy() for c, lab in enumerate(labels) if c != ti}
    return Table(time, columns, in_degrees, metadata, path)


_TRANSLATION_RE = re.compile(r"(^|_)t[xyz]$")


def _default_type(label: str, short: str) -> tuple[str, str, bool]:
    """(type, unit, rotational) guessed from an OpenSim column label."""
    low = short.lower()
    if re.search(r"(^|_)force_.*v[xyz]$", low) or re.search(r"_force_v[xyz]$", low):
        return "GRF", "N", False
    if re.search(r"(^|_)force_.*p[xyz]$", low):
        return "CoP", "m", False
    if "torque" in low:
        return "GRM", "N m", False
    if low.endswith("_speed"):
        if _TRANSLATION_RE.search(low[:-len("_speed")]):
            return "coordinate_speed", "m/s", False
        return "coordinate_speed", "rad/s", True
    if _TRANSLATION_RE.search(low):
        return "translation", "m", False
    return "angle", "rad", True


def to_tracking(table: Table, columns: Iterable[str] | None = None, *,
                var: float | Mapping[str, float | np.ndarray] | None = None,
                types: Mapping[str, str] | None = None,
                rotational: Iterable[str] | None = None,
                path: str | None = None) -> TrackingData:
    """Turn a :class:`Table` into :class:`TrackingData` time series.

    ``columns``: labels or coordinate names to use (default: all but time). Names are mapped
    with :func:`coordinate_name`. ``types``: short name -> type; otherwise guessed
    (``*_tx/ty/tz`` -> translation [m], ``*force*_v?`` -> GRF [N], ``*force*_p?`` -> CoP
    [m], ``*torque*`` -> GRM [N m], ``*_speed`` (from ``.../speed`` labels) ->
    coordinate_speed [m/s or rad/s], anything else -> angle [rad]; these guesses are for
    coordinate/GRF tables -- pass ``types``/``rotational`` for anything else). ``rotational``: short
    names to convert deg -> rad when ``table.in_degrees`` (default: the angle columns).
    ``var``: variance, a number for all, or name -> number/array; default 1. The
    samples are the table rows (n_samples = number of rows)."""
    src = path if path is not None else table.path
    labels = list(table.columns) if columns is None else list(columns)
    rot = None if rotational is None else set(rotational)
    n = table.n_rows
    variables: dict[tuple[str, str], Variable] = {}
    for lab in labels:
        if lab in table.columns:
            full = lab
        else:
            hits = [c for c in table.columns if coordinate_name(c) == lab]
            if len(hits) != 1:
                what = "not found" if not hits else f"ambiguous ({', '.join(hits)})"
                raise _err(src, f"column {lab}: {what}")
            full = hits[0]
        short = coordinate_name(full)
        typ, unit, is_rot = _default_type(full, short)
        if types is not None and short in types:
            typ = types[short]
            unit = {"angle": "rad", "translation": "m"}.get(typ, unit)
            is_rot = typ == "angle"
        if rot is not None:
            is_rot = short in rot
        mean = np.asarray(table.columns[full], dtype=float).copy()
        if table.in_degrees and is_rot:
            mean = mean * _DEG
        if var is None:
            v = np.ones(n)
        elif isinstance(var, Mapping):
            vv = var.get(short, var.get(full, 1.0))
            v = np.broadcast_to(np.asarray(vv, dtype=float), (n,)).copy()
        else:
            v = np.full(n, float(var))
        if not np.all(np.isfinite(v)) or np.any(v < 0):
            raise _err(src, f"column {full}: variance must be finite and >= 0")
        key = (typ, short)
        if key in variables:
            raise _err(src, f"column {full}: maps to {typ}/{short}, which is already taken")
        variables[key] = Variable(typ, short, unit, mean, v)
    return TrackingData(src, variables, {}, n)


def _fmt(x: float) -> str:
    return repr(float(x)) if math.isfinite(x) else ("NaN" if math.isnan(x) else
                                                   ("inf" if x > 0 else "-inf"))


def write_storage(path: str | os.PathLike, time, columns: Mapping[str, Sequence[float]],
                  in_degrees: bool = False, name: str | None = None,
                  metadata: Mapping[str, str] | None = None) -> str:
    """Write an OpenSim-4 compatible storage file (``.sto`` or ``.mot``), atomically.

    Header: optional name line, ``version=1``, ``nRows``, ``nColumns`` (including time),
    ``inDegrees=yes/no``, extra ``metadata`` key=value lines, ``endheader``; then the
    tab separated label row ``time<TAB>...`` and data rows (full float precision).
    The file is written to a temporary file in the same directory and moved into place
    with :func:`os.replace`. Returns the path."""
    path = os.fspath(path)
    t = np.asarray(time, dtype=float).ravel()
    n = len(t)
    labels = list(columns)
    for lab in labels:
        if not lab or any(ch in lab for ch in "\t\r\n") or lab == "time":
            raise _err(path, f"column {_short(lab)}: invalid label for a storage file")
    cols = []
    for lab in labels:
        c = np.asarray(columns[lab], dtype=float).ravel()
        if len(c) != n:
            raise _err(path, f"column {lab}: {len(c)} values, but time has {n}")
        cols.append(c)
    data = np.column_stack([t] + cols) if n else np.zeros((0, len(labels) + 1))

    out = []
    if name:
        if "\n" in name or "=" in name:
            raise _err(path, f"name {_short(name)}: must be one line without '='")
        out.append(name)
    out.append("version=1")
    out.append(f"nRows={n}")
    out.append(f"nColumns={len(labels) + 1}")
    out.append(f"inDegrees={'yes' if in_degrees else 'no'}")
    for k, v in (metadata or {}).items():
        if k in ("version", "nRows", "nColumns", "inDegrees"):
            continue
        if any(ch in f"{k}{v}" for ch in "\r\n") or "=" in k:
            raise _err(path, f"metadata {_short(k)}: invalid key/value")
        out.append(f"{k}={v}")
    out.append("endheader")
    out.append("\t".join(["time"] + labels))
    for row in data:
        out.append("\t".join(_fmt(x) for x in row))
    text = "\n".join(out) + "\n"

    d = os.path.dirname(os.path.abspath(path))
    fd, tmp = tempfile.mkstemp(prefix="." + os.path.basename(path) + ".", suffix=".tmp",
                               dir=d)
    try:
        with os.fdopen(fd, "w", encoding="utf-8", newline="\n") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise
    return path


def write_mot(path: str | os.PathLike, time, columns: Mapping[str, Sequence[float]],
              in_degrees: bool = False, name: str | None = None,
              metadata: Mapping[str, str] | None = None) -> str:
    """Same as :func:`write_storage` (the format of .mot and .sto is the same); the name
    line defaults to the file name, as OpenSim's motion files carry one."""
    if name is None:
        name = os.path.basename(os.fspath(path))
    return write_storage(path, time, columns, in_degrees=in_degrees, name=name,
                         metadata=metadata)
