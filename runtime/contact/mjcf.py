"""Robot description -> MuJoCo MJCF with the stance foot free in the sagittal plane on a floor.

Reads the description as a build's manifest holds it (``build.description``, a
dict), so that no symbolic code is needed. The model:

* the root link (the stance foot) hangs from the world by three joints: ``foot_x``
  (slide along x), ``foot_z`` (slide along z) and ``foot_pitch`` (hinge about +y
  at the foot frame's origin). At ``qpos = 0`` the foot frame is the world frame,
  as in the welded model;
* every other link is a body at its joint's ``origin`` (x, 0, z) in the parent
  frame, turned by the fixed ``pitch`` about y, with a hinge about ``(0, +-1, 0)``
  named like the joint and limited to the joint's ``limits`` (rad). A positive
  angle turns +z toward +x about +y in both conventions;
* mass, CoM and the inertia about y from the description (``<inertial>``; the
  geoms carry no mass). The out-of-plane inertias equal ``iyy`` (planar motion
  never excites them). Zero inertias (point masses) become ``POINT_INERTIA``; a
  root with zero inertia gets that of a uniform bar as long as the sole (it only
  matters once the foot moves, which the welded model never does);
* collision geometry: the stance sole is a box from the heel to the toe of the
  description's ``support`` with its bottom face on the foot frame's z = 0
  (``SOLE_HALF_WIDTH`` wide, ``SOLE_HALF_HEIGHT`` thick); every other link has a
  capsule of radius ``LINK_RADIUS`` from its frame origin to each of its named
  points (the swing foot's heel and toe included), except the links attached to the
  stance foot itself (their joint sits on the foot, e.g. at the ground for an ankle
  on the sole). Links collide with the floor only, never with each other.

Contact settings (:class:`ContactSettings`, all documented there) default to the
values measured to make the sole's centre of pressure equal the welded model's
ZMP to well below 0.1 mm in a static posture (tests/test_validate.py measures it).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any, Mapping
from xml.sax.saxutils import quoteattr

__all__ = ["ContactSettings", "to_mjcf", "FOOT_JOINTS", "SOLE_GEOM", "SWING_SOLE_GEOM", "FLOOR_GEOM", "POINT_INERTIA",
           "SOLE_HALF_WIDTH", "SOLE_HALF_HEIGHT", "LINK_RADIUS"]

#: names of the three joints that free the stance foot in the sagittal plane (qpos order)
FOOT_JOINTS = ("foot_x", "foot_z", "foot_pitch")
#: geom names of the stance sole and the floor
SOLE_GEOM, FLOOR_GEOM = "stance_sole", "floor"
#: geom name of the stepping foot's sole box (``to_mjcf(..., swing_sole=...)``, the stepping backup)
SWING_SOLE_GEOM = "swing_sole"
#: inertia (kg m^2) given to a non-root point mass (MuJoCo needs > 0); far below any tolerance
POINT_INERTIA = 1e-9
#: stance sole box: half width (y) and half thickness (z), m
SOLE_HALF_WIDTH, SOLE_HALF_HEIGHT = 0.05, 0.005
#: radius of the link capsules (m): a body point this close to the floor touches it
LINK_RADIUS = 0.005


@dataclass(frozen=True)
class ContactSettings:
    """MuJoCo settings of the validation model (SI units).

    * ``timestep`` 0.5 ms: two MuJoCo steps per 1 ms control step, and well below
      ``solref[0] / 2`` (MuJoCo's stability requirement for soft contact);
    * ``integrator`` implicitfast: implicit in the velocity-dependent forces, stable with
      the stiff contact at this step;
    * ``cone`` elliptic with ``condim`` 3 (normal + the in-plane and lateral friction):
      the friction cone as Coulomb's, not its pyramid approximation;
    * ``solver`` Newton with ``iterations`` 100 and ``tolerance`` 1e-10: the contact
      forces converged, so the CoP is the solver's exact answer, not a half-converged one;
    * ``solref`` (0.005 s, 1): a critically damped contact with a 5 ms time constant,
      stiff enough that the foot sinks well under a millimetre and still 10 steps per
      time constant; ``solimp`` MuJoCo's default (0.9, 0.95, 0.001, 0.5, 2);
    * ``friction`` (sliding) from the scenario (``contact.friction``, default 1.5; the push
      scenario needs at most about 0.14), torsional/rolling 0 (planar, no rolling resistance).
    """

    timestep: float = 0.0005
    integrator: str = "implicitfast"
    cone: str = "elliptic"
    solver: str = "Newton"
    iterations: int = 100
    tolerance: float = 1e-10
    solref: tuple[float, float] = (0.005, 1.0)
    solimp: tuple[float, float, float, float, float] = (0.9, 0.95, 0.001, 0.5, 2.0)
    friction: float = 1.5

    def to_dict(self) -> dict[str, Any]:
        """The settings as plain JSON values."""
        d = asdict(self)
        d["solref"], d["solimp"] = list(self.solref), list(self.solimp)
        return d


def _f(x: float) -> str:
    return repr(float(x))


def _v(*xs: float) -> str:
    return " ".join(_f(x) for x in xs)


def _quat_y(angle: float) -> str:
    """Quaternion (w, x, y, z) of a rotation by ``angle`` about +y."""
    return _v(math.cos(angle / 2), 0.0, math.sin(angle / 2), 0.0)


def to_mjcf(description: Mapping[str, Any], contact: ContactSettings = ContactSettings(),
            floor_size: float = 5.0, swing_sole: Mapping[str, Any] | None = None) -> str:
    """The MJCF text of ``description`` (a description dict, e.g. ``build.description``)
    free on a floor, with the contact settings ``contact``. ``swing_sole`` (a backup build's
    ``manifest["swing_foot"]``: link, heel, toe) gives that link a sole box ``SWING_SOLE_GEOM``
    from its heel to its toe point, bottom face on their line, in place of its point capsules
    (the stepping backup lands it flat); None (default): the model is unchanged."""
    links = list(description["links"])
    root = links[0]
    heel, toe = (float(s) for s in description["support"])
    g = float(description.get("gravity", 9.81))
    children: dict[str, list[Mapping[str, Any]]] = {}
    for lk in links[1:]:
        children.setdefault(str(lk["parent"]), []).append(lk)
    solref, solimp = _v(*contact.solref), _v(*contact.solimp)
    mu = _f(contact.friction)
    out: list[str] = [
        f'<mujoco model={quoteattr(str(description["name"]) + "_free_foot")}>',
        '  <compiler angle="radian" autolimits="true" inertiafromgeom="false"/>',
        f'  <option timestep="{_f(contact.timestep)}" integrator="{contact.integrator}" cone="{contact.cone}" '
        f'solver="{contact.solver}" iterations="{int(contact.iterations)}" tolerance="{_f(contact.tolerance)}" '
        f'gravity="0 0 {_f(-g)}"/>',
        '  <default>',
        # robot geoms (contype 2) touch the floor (conaffinity 1) but never each other
        f'    <geom contype="2" conaffinity="1" condim="3" friction="{mu} 0 0" solref="{solref}" '
        f'solimp="{solimp}" density="0"/>',
        '  </default>',
        '  <worldbody>',
        f'    <geom name="{FLOOR_GEOM}" type="plane" size="{_v(floor_size, floor_size, 0.1)}" contype="1" '
        f'conaffinity="1"/>',
        f'    <body name={quoteattr(str(root["name"]))} pos="0 0 0">',
        f'      <joint name="{FOOT_JOINTS[0]}" type="slide" axis="1 0 0" limited="false"/>',
        f'      <joint name="{FOOT_JOINTS[1]}" type="slide" axis="0 0 1" limited="false"/>',
        f'      <joint name="{FOOT_JOINTS[2]}" type="hinge" axis="0 1 0" limited="false"/>',
    ]
    root_i = float(root["inertia"]) or float(root["mass"]) * (toe - heel) ** 2 / 12.0
    out.append(_inertial(root, root_i, "      "))
    out.append(f'      <geom name="{SOLE_GEOM}" type="box" size="{_v((toe - heel) / 2, SOLE_HALF_WIDTH, SOLE_HALF_HEIGHT)}" '
               f'pos="{_v((heel + toe) / 2, 0.0, SOLE_HALF_HEIGHT)}"/>')
    for lk in children.get(str(root["name"]), []):
        _body(lk, children, out, "      ", collide=False, sole=swing_sole)
    out += ['    </body>', '  </worldbody>', '</mujoco>']
    return "\n".join(out) + "\n"


def _inertial(lk: Mapping[str, Any], iyy: float, ind: str) -> str:
    i = max(float(iyy), POINT_INERTIA)
    cx, cz = (float(c) for c in lk["com"])
    return f'{ind}<inertial pos="{_v(cx, 0.0, cz)}" mass="{_f(lk["mass"])}" diaginertia="{_v(i, i, i)}"/>'


def _body(lk: Mapping[str, Any], children: Mapping[str, list], out: list[str], ind: str,
          collide: bool = True, sole: Mapping[str, Any] | None = None) -> None:
    j = lk["joint"]
    ox, oz = (float(c) for c in j["origin"])
    axis = -1.0 if str(j.get("axis", "y")).strip() in ("-y", "-1") else 1.0
    lo, hi = (float(x) for x in j["limits"])
    out.append(f'{ind}<body name={quoteattr(str(lk["name"]))} pos="{_v(ox, 0.0, oz)}" '
               f'quat="{_quat_y(float(j.get("pitch", 0.0)))}">')
    out.append(f'{ind}  <joint name={quoteattr(str(j["name"]))} type="hinge" axis="{_v(0.0, axis, 0.0)}" '
               f'range="{_v(lo, hi)}" limited="true"/>')
    out.append(_inertial(lk, float(lk["inertia"]), ind + "  "))
    is_sole = sole is not None and str(lk["name"]) == str(sole["link"])
    if is_sole:
        (hx, hz), (tx, _tz) = (lk["points"][sole["heel"]], lk["points"][sole["toe"]])
        out.append(f'{ind}  <geom name="{SWING_SOLE_GEOM}" type="box" '
                   f'size="{_v((float(tx) - float(hx)) / 2, SOLE_HALF_WIDTH, SOLE_HALF_HEIGHT)}" '
                   f'pos="{_v((float(hx) + float(tx)) / 2, 0.0, float(hz) + SOLE_HALF_HEIGHT)}"/>')
    for pname, (px, pz) in (lk.get("points") or {}).items() if collide and not is_sole else ():
        px, pz = float(px), float(pz)
        name = quoteattr(f"{lk['name']}:{pname}")
        if math.hypot(px, pz) < 1e-9:
            out.append(f'{ind}  <geom name={name} type="sphere" size="{_f(LINK_RADIUS)}" pos="0 0 0"/>')
        else:
            out.append(f'{ind}  <geom name={name} type="capsule" size="{_f(LINK_RADIUS)}" '
                       f'fromto="{_v(0.0, 0.0, 0.0, px, 0.0, pz)}"/>')
    for ch in children.get(str(lk["name"]), []):
        _body(ch, children, out, ind + "  ", sole=sole)
    out.append(f"{ind}</body>")
