"""OpenSim Moco's 3-D walking example (``example3DWalking``) in ocpkit: the model ``moco3d``
(the ``osim`` model of subject_walk_scaled prepared as the example prepares it), the terms
``track-contact`` (MocoContactTrackingGoal) and ``initial-window``, the tasks ``moco3d-torque``
and ``moco3d-muscle`` and the pipeline ``moco3d`` (docs/moco3d.md)."""
