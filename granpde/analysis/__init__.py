"""Analyses built on the two solvers: `compare` (the relaxation against the
steady solution), `sensitivity`, `stability` (the spectrum), `continuation`
(pseudo-arclength), `branch` (steady branches), `fit` and `fit_joint`
(calibration against measured profiles)."""
