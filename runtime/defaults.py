"""Default settings shared by the library functions and the command line, so a
command's ``--help`` and the API agree (one place, no imports).

Phase-plane analysis (:mod:`zmpguard.runtime.phase`, ``zmpguard phase``):
"""

from __future__ import annotations

__all__ = ["PHASE_GRID", "PHASE_HORIZON", "PHASE_DT", "PHASE_OMEGA"]

#: initial conditions per axis of the switched-boundedness grid (N x N)
PHASE_GRID = 41
#: integration horizon of the phase-plane rollouts, s
PHASE_HORIZON = 3.0
#: step of the phase-plane rollouts (RK4), s
PHASE_DT = 1e-3
#: nominal gains for the corrective-mode eigenvalues: triple pole at -omega, 1/s
PHASE_OMEGA = 7.0
