"""Hook implementations of the built-in OpenSim-reader plugin."""
from __future__ import annotations

from ocpkit import hookimpl


def osim_skeleton_model(path: str = "runmad/runMaD.osim", scale: float | None = None,
                        cache_dir: str | None = None):
    """A skeleton-only model of any supported .osim file (q, q̇ states; EOM rows).

    ``path`` is absolute or relative to the data folder; EOM rows are divided by ``scale``
    (default: body weight).
    """
    from ocpkit.errors import OcpkitError
    from ocpkit.model import Model

    from .component import SkeletonComponent
    from .multibody import Skeleton
    from .osim import OsimError, read_osim
    from ocpkit.data import data_file
    path = str(data_file(path))
    try:
        om = read_osim(path)
    except OsimError as e:
        raise OcpkitError(str(e)) from None
    sk = Skeleton.from_osim(om, cache_dir=cache_dir)
    s = scale if scale is not None else max(om.total_mass * float((om.gravity ** 2).sum() ** 0.5), 1.0)
    m = Model(f"osim:{om.name}", [SkeletonComponent(sk, scale=s)], meta={"body_weight": s})
    m.skeleton = sk
    return m


@hookimpl
def ocpkit_models():
    from .model import osim_model
    return {"osim-skeleton": osim_skeleton_model, "osim": osim_model}


@hookimpl
def ocpkit_components():
    from .component import SkeletonComponent
    return {"skeleton": SkeletonComponent}


@hookimpl
def ocpkit_constraints():
    from .constraints import MinDistance
    return {"min-distance": MinDistance}
