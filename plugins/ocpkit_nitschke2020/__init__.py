"""The application of Nitschke et al. (2020, Sci Rep 10:17655) as a plugin: standing, straight
running and curved running of the runMaD model, its pipeline (``ocpkit run nitschke2020``,
alias ``ocpkit paper``), metrics (heel contact, peak vertical GRF, fitted circle radius,
agreement with the straight- and curved-running data), report sections and Figs 4–6, and the
curved-radius study.  It uses only ocpkit's public hooks; the model and tasks are
``ocpkit_runmad``'s, the OpenSim files ``ocpkit_osim``'s."""
