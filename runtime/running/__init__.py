"""Running: closed-loop runs on zmpguard's own plant (the stance foot welded) and the
controller in a loop someone else owns.

Holds :mod:`~zmpguard.runtime.running.simulate` (planar runs, their results and summaries),
:mod:`~zmpguard.runtime.running.simulate_spatial` (3-D runs),
:mod:`~zmpguard.runtime.running.steploop` (the compiled loop stepped from Python),
:mod:`~zmpguard.runtime.running.controller` (the ``Controller`` plug-in) and
:mod:`~zmpguard.runtime.running.batch` (many runs, push limits),
:mod:`~zmpguard.runtime.running.verdict` (the lean verdict of a pushed run, as the summary judges it) and
:mod:`~zmpguard.runtime.running.motors` (the motors' effort limits, where every plant saturates). May import the base,
``loading`` and ``setup``.
"""
