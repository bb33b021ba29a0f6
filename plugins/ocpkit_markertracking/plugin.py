"""Hook implementations of the marker-tracking plugin."""
from __future__ import annotations

from pathlib import Path

from ocpkit import hookimpl

HERE = Path(__file__).parent


@hookimpl
def ocpkit_objectives():
    from .terms import TrackCoordinates, TrackGRF, TrackMarkers
    return {"track-markers": TrackMarkers, "track-coordinates": TrackCoordinates, "track-grf": TrackGRF}


@hookimpl
def ocpkit_constraints():
    from .constraints import FirstNodeDynamics
    return {"first-node-dynamics": FirstNodeDynamics}


@hookimpl
def ocpkit_transcriptions():
    from .constraints import StaticContactOffset
    return {"static-cp-offset": StaticContactOffset}


@hookimpl
def ocpkit_tasks():
    return {p.stem: p for p in sorted((HERE / "tasks").glob("*.toml"))}
