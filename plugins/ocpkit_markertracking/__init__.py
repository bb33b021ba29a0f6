"""Marker and GRF tracking of straight running, curved running and a v-cut (Nitschke et al. 2023).

The participant's runMaD model (``Participant_02.osim``) tracks measured 3-D marker trajectories
and all GRF components directly ("marker tracking"), or the inverse-kinematics angles and pelvis
translations with the GRF ("angle tracking"); see docs/markertracking.md.
"""
