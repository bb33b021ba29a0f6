"""DeGrooteFregly2016 muscles of the moco2d model: the generic implementation lives in
:mod:`ocpkit_osim.muscles` (shared with the ``osim`` model factory); re-exported here."""

from ocpkit_osim.muscles import (
    DGFMuscles,
    DGFParams,
    activation_rate,
    active_force_length,
    coordinate_actuators,
    force_velocity,
    passive_force_length,
    read_coordinate_actuators,
    read_dgf_params,
    tendon_force,
)

__all__ = [
    "DGFMuscles",
    "DGFParams",
    "activation_rate",
    "active_force_length",
    "coordinate_actuators",
    "force_velocity",
    "passive_force_length",
    "read_coordinate_actuators",
    "read_dgf_params",
    "tendon_force",
]
