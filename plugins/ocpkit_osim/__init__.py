"""OpenSim model reader and generated C multibody dynamics for ocpkit."""
from .osim import CoupledCoordinate, OsimError, OsimModel, read_osim
from .build import BuildError
from .multibody import Skeleton

__all__ = ["CoupledCoordinate", "OsimError", "OsimModel", "read_osim", "BuildError", "Skeleton"]
