"""Which MUMPS IPOPT factorises with: the wheel's, or a compatible system library.

IPOPT from ``cyipopt-wheels`` carries MUMPS 5.5.1 built with MUMPS's own orderings only (AMD,
AMF, QAMD; asking for PORD, SCOTCH or METIS silently falls back to QAMD) on a single-threaded
OpenBLAS 0.3.15.  On runMaD's 50-interval KKT system that costs ≈ 1 s per iteration.  Debian's
``libmumps-seq-5.5`` is the same MUMPS release built with SCOTCH; with its nested-dissection
ordering an iteration costs about half (docs/benchmarks.md, "The linear algebra").  The two
agree to rounding on the same matrix, but the last bits differ, so a long solve can take another
path and end in another local optimum.

IPOPT reaches MUMPS through one C symbol, ``dmumps_c``.  Loading a compatible MUMPS library
with ``RTLD_GLOBAL`` *before* cyipopt is imported puts its ``dmumps_c`` first in the process's
global symbol scope, so the wheel's IPOPT binds to it.  The system library is taken only when
its MUMPS version string equals that of the MUMPS shipped with IPOPT, whose header IPOPT was
compiled against (the ``DMUMPS_STRUC_C`` layout IPOPT fills depends on it), and when its BLAS
is an optimised one (OpenBLAS; Debian's reference BLAS would be slower than the wheel).

Environment
-----------
``OCPKIT_MUMPS``
    ``auto`` (default): a compatible system MUMPS if one is installed, else the wheel's.
    ``wheel``: always the wheel's.  A path: that library (it must be compatible; an
    incompatible or missing file is an error).
``OPENBLAS_NUM_THREADS``
    If set, the system OpenBLAS keeps that thread count; otherwise it gets one thread.  The
    wheel's OpenBLAS is single-threaded whatever is set.
``SCOTCH_PTHREAD_NUMBER``
    Set to 1 unless already set: SCOTCH's multi-threaded ordering differs from run to run,
    which would make solves irreproducible.
"""

from __future__ import annotations

import ctypes
import glob
import importlib.util
import os
import re
import subprocess
import sys
from dataclasses import asdict, dataclass
from pathlib import Path

from .errors import OcpkitError

ENV = "OCPKIT_MUMPS"
#: MUMPS's orderings by ``mumps_pivot_order`` (ICNTL(7)); 1 (given by the caller) IPOPT cannot use.
ORDERINGS = {0: "AMD", 2: "AMF", 3: "SCOTCH", 4: "PORD", 5: "METIS", 6: "QAMD", 7: "automatic"}
#: MUMPS ordering used with a system MUMPS unless the task sets one: SCOTCH.
SYSTEM_PIVOT_ORDER = 3
_VERSION = re.compile(rb"(?<![0-9.])(5\.\d{1,2}\.\d{1,2})\x00")
_SEARCH = ("/usr/lib/x86_64-linux-gnu", "/usr/lib/aarch64-linux-gnu", "/usr/lib64", "/usr/lib", "/usr/local/lib")


@dataclass
class MumpsChoice:
    """The MUMPS IPOPT uses in this process.

    Attributes
    ----------
    kind : str
        ``"wheel"`` or ``"system"``.
    path : str
        The library providing ``dmumps_c`` (empty for the wheel's when not located).
    version : str
        MUMPS version (for the wheel: that of the MUMPS it ships, IPOPT's header).
    blas : str
        The BLAS build the system library runs on (``openblas_get_config()``), or ``""``.
    reason : str
        Why this one (e.g. why a system library was not taken).
    """

    kind: str
    path: str = ""
    version: str = ""
    blas: str = ""
    reason: str = ""

    def as_dict(self) -> dict:
        """For ``result.json`` (``extra.linear_solver``)."""
        return asdict(self)


_choice: MumpsChoice | None = None


def versions_in(path: str | Path) -> set[str]:
    """MUMPS-like version strings (``5.x.y``, NUL-terminated) embedded in a binary: MUMPS's C
    interface writes its version into ``DMUMPS_STRUC_C.version_number``."""
    try:
        data = Path(path).read_bytes()
    except OSError:
        return set()
    return {m.decode() for m in _VERSION.findall(data)}


def wheel_mumps() -> str:
    """Path of the MUMPS library shipped with cyipopt's IPOPT (``""`` if not found, e.g. a
    cyipopt built against a system IPOPT)."""
    try:
        spec = importlib.util.find_spec("cyipopt")
    except (ImportError, ValueError):  # a stand-in module without a spec
        return ""
    if spec is None or not spec.submodule_search_locations:
        return ""
    site = Path(list(spec.submodule_search_locations)[0]).parent
    found = sorted(glob.glob(str(site / "cyipopt*.libs" / "libcoinmumps*.so*")))
    return found[0] if found else ""


def system_candidates() -> list[str]:
    """Sequential double-precision MUMPS libraries installed on the system (Debian's naming)."""
    found: list[str] = []
    for d in _SEARCH:
        found += sorted(glob.glob(os.path.join(d, "libdmumps_seq-*.so")))
    try:
        out = subprocess.run(["ldconfig", "-p"], capture_output=True, text=True, timeout=10).stdout
        found += re.findall(r"=>\s*(\S*libdmumps_seq-[\d.]+\.so)\s*$", out, re.M)
    except (OSError, subprocess.SubprocessError):
        pass
    seen, out_ = set(), []
    for p in found:
        rp = os.path.realpath(p)
        if rp not in seen and os.path.exists(rp):
            seen.add(rp)
            out_.append(p)
    return out_


def openblas_config(path: str) -> tuple[str, ctypes.CDLL | None]:
    """``openblas_get_config()`` of the library at ``path`` and the library, or ``("", None)``
    if it is not an OpenBLAS with plain symbols (numpy's and scipy's are prefixed).  Opened with
    local scope: nothing is interposed."""
    try:
        lib = ctypes.CDLL(path, mode=ctypes.RTLD_LOCAL)
        lib.openblas_get_config.restype = ctypes.c_char_p
        return lib.openblas_get_config().decode(), lib
    except (OSError, AttributeError):
        return "", None


def _blas_of(path: str) -> tuple[str, ctypes.CDLL | None]:
    """:func:`openblas_config` of the BLAS the library at ``path`` links."""
    try:
        ldd = subprocess.run(["ldd", path], capture_output=True, text=True, timeout=10).stdout
    except (OSError, subprocess.SubprocessError):
        return "", None
    m = re.search(r"libblas\.so\.3 => (\S+)", ldd) or re.search(r"\S*openblas\S*\.so\S* => (\S+)", ldd)
    return openblas_config(m.group(1)) if m else ("", None)


def select_mumps() -> MumpsChoice:
    """Choose the MUMPS for this process (once; call before cyipopt is imported).

    Raises
    ------
    OcpkitError
        ``OCPKIT_MUMPS`` names a missing or incompatible library.
    """
    global _choice
    if _choice is not None:
        return _choice
    mode = os.environ.get(ENV, "auto").strip() or "auto"
    # IPOPT was compiled against the header of the MUMPS it ships with: the struct layout to match
    shipped = wheel_mumps()
    wanted = versions_in(shipped) if shipped else set()
    wheel = MumpsChoice("wheel", shipped, ",".join(sorted(wanted)))
    if mode == "wheel":
        _choice = wheel
        return _choice
    if "cyipopt" in sys.modules:
        if mode != "auto":
            raise OcpkitError(
                f"{ENV}={mode}: cyipopt was imported before ocpkit chose MUMPS; "
                "import ocpkit first or unset the variable"
            )
        wheel.reason = "cyipopt imported before ocpkit"
        _choice = wheel
        return _choice
    explicit = mode != "auto"
    if explicit and not os.path.isfile(mode):
        raise OcpkitError(f"{ENV}={mode}: no such library file")
    reasons = []
    for path in [mode] if explicit else system_candidates():
        have = versions_in(path)
        if not wanted or not (have & wanted):
            why = (
                f"{path}: MUMPS {','.join(sorted(have)) or '?'}, IPOPT was built for "
                f"{','.join(sorted(wanted)) or '? (no MUMPS found in the wheel)'}"
            )
            if explicit:
                raise OcpkitError(f"{ENV}={mode}: incompatible MUMPS ({why})")
            reasons.append(why)
            continue
        blas, blas_lib = _blas_of(path)
        if not blas and not explicit:
            reasons.append(f"{path}: its BLAS is not OpenBLAS (reference BLAS would be slower)")
            continue
        # SCOTCH 7 orders with several threads by default, and then not the same way twice:
        # the factor of one KKT matrix varied between 6.79 and 6.99 M doubles from run to run,
        # so two runs of one command took different IPOPT paths.  One thread is deterministic.
        os.environ.setdefault("SCOTCH_PTHREAD_NUMBER", "1")
        try:
            ctypes.CDLL(path, mode=ctypes.RTLD_GLOBAL)
        except OSError as e:
            if explicit:
                raise OcpkitError(f"{ENV}={mode}: cannot load: {e}") from None
            reasons.append(f"{path}: {e}")
            continue
        _one_blas_thread(blas_lib)
        _choice = MumpsChoice("system", path, ",".join(sorted(have & wanted)), blas)
        return _choice
    wheel.reason = "; ".join(reasons) if reasons else "no system MUMPS installed"
    _choice = wheel
    return _choice


def _one_blas_thread(lib: ctypes.CDLL | None) -> None:
    """One BLAS thread unless ``OPENBLAS_NUM_THREADS`` says otherwise: with the extended L-BFGS
    system a second thread gains nothing per iteration (docs/benchmarks.md), and the
    multi-start batches already run one process per core."""
    if lib is None or "OPENBLAS_NUM_THREADS" in os.environ:
        return
    try:
        fn = lib.openblas_set_num_threads
    except AttributeError:
        return
    fn.argtypes = [ctypes.c_int]
    fn(1)


def ipopt_defaults(choice: MumpsChoice) -> dict:
    """IPOPT options that go with the chosen MUMPS (merged under a task's own options)."""
    return {"mumps_pivot_order": SYSTEM_PIVOT_ORDER} if choice.kind == "system" else {}
