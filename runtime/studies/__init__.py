"""Studies: many runs asked one question, and the demos.

Holds balance margins (``margins``), Monte-Carlo pushes (``montecarlo``), the failure
criterion (``failure``), the zero-dynamics phase plane (``phase``), motor against rigid
actuators (``actuators``), the probe push (``probes``; its lean verdict is
:mod:`zmpguard.runtime.running.verdict`),
where the runs execute (``executors``: serial, threads, processes, Dask), the studies'
figures (``margin_plots``, ``phase_plots``) and the demos (``demo``, ``spatial_demo``). May
import every other stage.
"""
