"""Setup: what to run on a robot, before anything runs.

Holds the scenario files' loaders and checks (:mod:`~zmpguard.runtime.setup.scenario` for
planar robots, :mod:`~zmpguard.runtime.setup.scenario_spatial` for 3-D ones) and the desired
joint trajectories (:mod:`~zmpguard.runtime.setup.trajectory`). The bundled YAML files stay
package data of :mod:`zmpguard.runtime` (``scenarios/``, ``scenarios_spatial/``). May import
the runtime's base only (a loaded build is passed in, never imported).
"""
