"""Contact: the compiled controller against real contact (MuJoCo, the stance foot free).

Holds :mod:`~zmpguard.runtime.contact.mjcf` (description -> MJCF),
:mod:`~zmpguard.runtime.contact.validate` (planar robots),
:mod:`~zmpguard.runtime.contact.validate_spatial` (3-D robots) and
:mod:`~zmpguard.runtime.contact.mujoco_result` (a MuJoCo run in the shape of a run result).
MuJoCo is imported only when a run starts. May import the base, ``loading``, ``setup`` and
``running``.
"""
