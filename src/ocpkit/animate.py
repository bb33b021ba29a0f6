"""Animations of results: the first plugin that can animate a result writes the file (hook
``ocpkit_animation``; the skeleton stick figure of ``ocpkit_osim``, the pendulum of
``ocpkit_pendulum``).  ``ocpkit animate RESULT`` calls :func:`animate`."""

from __future__ import annotations

from .postprocess import animate

__all__ = ["animate"]
