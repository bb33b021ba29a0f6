"""OpenSim model reader and generated C multibody dynamics for ocpkit."""
from .osim import OsimError, OsimModel, read_osim
from .build import BuildError
from .multibody import Skeleton

__all__ = ["OsimError", "OsimModel", "read_osim", "BuildError", "Skeleton"]
