"""OpenSim Moco's 2-D walking example in ocpkit: DeGrooteFregly2016 muscles (rigid tendon),
smooth sphere–half-space contact, the model ``moco2d``, a left/right ``symmetry`` constraint,
Moco-style integral objectives and the tasks ``moco2d-tracking`` / ``moco2d-prediction``."""
