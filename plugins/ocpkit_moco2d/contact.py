"""Smooth sphere–half-space contact of the moco2d model: the generic implementation lives in
:mod:`ocpkit_osim.contact` (shared with the ``osim`` model factory); re-exported here."""

from ocpkit_osim.contact import SmoothSphereContact, Sphere, read_spheres, sphere_force  # noqa: F401
