"""The arm's URDF, generated from the planner's DH table and a profile's link numbers.

Nothing here copies a length: every joint origin comes from
:class:`planner.arm.ArmModel`. Standard DH puts the fixed part of ``T_i``
*after* the joint rotation, URDF puts it before, so URDF link ``i`` is the DH
frame ``i-1`` turned by ``q_i + offset_i``::

    L_0 = F_0 (base),   L_i = F_{i-1} Rz(offset_i) Rz(q_i),   F_i = L_i Tz(d_i) Tx(a_i) Rx(alpha_i)

so joint ``i``'s origin in ``L_{i-1}`` is ``Tz(d_{i-1}) Tx(a_{i-1}) Rx(alpha_{i-1}) Rz(offset_i)``
(identity for the DH part of joint 1), its axis is z, and the fixed joint
``suction_point`` puts link ``cup`` at ``F_6`` (the suction point, z out of
the cup). In ``L_i`` the body of link ``i`` runs from the origin to
``(a_i, 0, d_i)``: a capsule of the profile's radius along that segment (written as
a cylinder with a sphere on each end, since URDF has no capsule), with
the inertia of a solid cylinder of that mass, length and radius, plus the
joint's armature (the reflected rotor inertia) added isotropically so the
tensor stays physical while the joint axis sees exactly ``armature`` more.
"""
from __future__ import annotations

import numpy as np

from planner.arm import ArmModel

from .profile import ArmProfile

LINK_NAMES = ("base", "link1", "link2", "link3", "link4", "link5", "link6", "cup")
JOINT_NAMES = ("joint1", "joint2", "joint3", "joint4", "joint5", "joint6")
#: PyBullet link index of the suction point (the fixed ``cup`` link).
CUP_LINK = 6


def _rz(t):
    c, s = np.cos(t), np.sin(t)
    return np.array([[c, -s, 0, 0], [s, c, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1.0]])


def _rx(t):
    c, s = np.cos(t), np.sin(t)
    return np.array([[1, 0, 0, 0], [0, c, -s, 0], [0, s, c, 0], [0, 0, 0, 1.0]])


def _trans(x, y, z):
    T = np.eye(4)
    T[:3, 3] = (x, y, z)
    return T


def dh_fixed(arm: ArmModel, i: int) -> np.ndarray:
    """``Tz(d_i) Tx(a_i) Rx(alpha_i)`` for joint index ``i`` (0-based)."""
    return _trans(0, 0, arm.d[i]) @ _trans(arm.a[i], 0, 0) @ _rx(arm.alpha[i])


def rpy_of(R: np.ndarray) -> tuple[float, float, float]:
    """URDF roll-pitch-yaw (``R = Rz(y) Ry(p) Rx(r)``) of a rotation matrix."""
    pitch = np.arctan2(-R[2, 0], np.hypot(R[0, 0], R[1, 0]))
    if np.hypot(R[0, 0], R[1, 0]) < 1e-12:
        return float(np.arctan2(-R[1, 2], R[1, 1])), float(pitch), 0.0
    return float(np.arctan2(R[2, 1], R[2, 2])), float(pitch), float(np.arctan2(R[1, 0], R[0, 0]))


def joint_origins(arm: ArmModel) -> list[np.ndarray]:
    """Origins of joints 1-6 and of the fixed suction-point joint, each in its parent link's frame."""
    out = []
    for i in range(6):
        fixed = np.eye(4) if i == 0 else dh_fixed(arm, i - 1)
        out.append(fixed @ _rz(arm.offset[i]))
    out.append(dh_fixed(arm, 5))
    return out


def _f(x) -> str:
    return repr(float(x))


def _origin(T) -> str:
    r, p, y = rpy_of(T[:3, :3])
    return f'<origin xyz="{_f(T[0, 3])} {_f(T[1, 3])} {_f(T[2, 3])}" rpy="{_f(r)} {_f(p)} {_f(y)}"/>'


def _align_z(u: np.ndarray) -> np.ndarray:
    """A rotation whose z axis is the unit vector ``u``."""
    z = u / np.linalg.norm(u)
    helper = np.array([1.0, 0, 0]) if abs(z[0]) < 0.9 else np.array([0, 1.0, 0])
    x = np.cross(helper, z)
    x /= np.linalg.norm(x)
    return np.column_stack([x, np.cross(z, x), z])


def link_inertia(mass: float, length: float, radius: float) -> np.ndarray:
    """Diagonal inertia of a solid cylinder along z (kg m^2) about its centre: ``(3,)``."""
    ixx = mass * (3 * radius ** 2 + length ** 2) / 12.0
    return np.array([ixx, ixx, mass * radius ** 2 / 2.0])


def link_geometry(arm: ArmModel, profile: ArmProfile) -> list[dict]:
    """Per link 1-6, in its URDF frame: segment end, COM, inertia tensor (3x3), collision shape."""
    L = profile.links
    arm_r = profile.servo.armature
    out = []
    for i in range(6):
        end = np.array([arm.a[i], 0.0, arm.d[i]])
        length = float(np.linalg.norm(end))
        m, r = L.mass[i], L.radius[i]
        R = _align_z(end) if length > 0 else np.eye(3)
        diag = np.array(L.inertia[i]) if L.inertia is not None else link_inertia(m, length, r)
        I = R @ np.diag(diag) @ R.T
        # reflected rotor inertia, added on all three axes so the tensor stays physical
        # (triangle inequality); about the joint axis it is exactly ``armature``
        I += arm_r[i] * np.eye(3)
        # collision: capsule inside the segment (link 6 stops where the cup begins)
        stop = length - (L.cup_length if i == 5 else 0.0)
        cyl = stop - 2 * r
        if cyl > 1e-4:
            shape = {"type": "capsule", "radius": r, "length": cyl,
                     "center": (end / length) * (stop / 2.0), "R": R}
        else:
            rr = max(min(r, stop / 2.0), 1e-3)
            shape = {"type": "sphere", "radius": rr, "center": (end / length) * (stop / 2.0) if length else end,
                     "R": np.eye(3)}
        out.append({"end": end, "length": length, "com": end / 2.0, "inertia": I, "mass": m, "shape": shape})
    return out


_COLORS = ["0.25 0.25 0.28 1", "0.85 0.45 0.1 1", "0.9 0.9 0.92 1", "0.85 0.45 0.1 1",
           "0.9 0.9 0.92 1", "0.85 0.45 0.1 1", "0.9 0.9 0.92 1", "0.1 0.1 0.1 1"]


def _geom(shape) -> str:
    if shape["type"] == "cylinder":
        return f'<cylinder radius="{_f(shape["radius"])}" length="{_f(shape["length"])}"/>'
    return f'<sphere radius="{_f(shape["radius"])}"/>'


def _primitives(shape) -> list[dict]:
    """The URDF primitives of a shape: a capsule (which URDF 1.0 lacks and ROS tools reject) becomes the
    same solid as a cylinder and a sphere on each end; a cylinder or a sphere stays itself."""
    if shape["type"] != "capsule":
        return [shape]
    axis = shape["R"][:, 2] * (shape["length"] / 2.0)
    cap = {"type": "sphere", "radius": shape["radius"], "R": np.eye(3)}
    return [{**shape, "type": "cylinder"}, {**cap, "center": shape["center"] - axis},
            {**cap, "center": shape["center"] + axis}]


def _shape_xml(shape, color, name) -> str:
    out = []
    for prim in _primitives(shape):
        T = np.eye(4)
        T[:3, :3] = prim["R"]
        T[:3, 3] = prim["center"]
        o = _origin(T)
        g = _geom(prim)
        material = f'<material name="{name}_color"><color rgba="{color}"/></material>'
        out.append(f'    <visual>{o}<geometry>{g}</geometry>{material}</visual>\n'
                   f'    <collision>{o}<geometry>{g}</geometry></collision>\n')
    return "".join(out)


def _inertial_xml(mass, com, I) -> str:
    return (f'    <inertial><origin xyz="{_f(com[0])} {_f(com[1])} {_f(com[2])}" rpy="0 0 0"/>'
            f'<mass value="{_f(mass)}"/>'
            f'<inertia ixx="{_f(I[0, 0])}" ixy="{_f(I[0, 1])}" ixz="{_f(I[0, 2])}" '
            f'iyy="{_f(I[1, 1])}" iyz="{_f(I[1, 2])}" izz="{_f(I[2, 2])}"/></inertial>\n')


def arm_urdf(arm: ArmModel, profile: ArmProfile) -> str:
    """URDF text of the arm: links base, link1..link6, cup; joints joint1..joint6 and suction_point."""
    L = profile.links
    origins = joint_origins(arm)
    geo = link_geometry(arm, profile)
    parts = [f'<?xml version="1.0"?>\n<robot name="{arm.name}">\n']
    base_h = 0.05
    base_shape = {"type": "cylinder", "radius": L.base_radius, "length": base_h,
                  "center": np.array([0, 0, base_h / 2]), "R": np.eye(3)}
    bI = np.diag(link_inertia(L.base_mass, base_h, L.base_radius))
    parts.append('  <link name="base">\n' + _inertial_xml(L.base_mass, [0, 0, base_h / 2], bI)
                 + _shape_xml(base_shape, _COLORS[0], "base") + '  </link>\n')
    for i in range(6):
        g = geo[i]
        parts.append(f'  <link name="{LINK_NAMES[i + 1]}">\n' + _inertial_xml(g["mass"], g["com"], g["inertia"])
                     + _shape_xml(g["shape"], _COLORS[i + 1], LINK_NAMES[i + 1]) + '  </link>\n')
    cup_shape = {"type": "cylinder", "radius": L.cup_radius, "length": L.cup_length,
                 "center": np.array([0, 0, -L.cup_length / 2]), "R": np.eye(3)}
    cI = np.diag(link_inertia(L.cup_mass, L.cup_length, L.cup_radius))
    # inertial origin at the suction point: PyBullet constraint frames are relative to it
    parts.append('  <link name="cup">\n' + _inertial_xml(L.cup_mass, [0, 0, 0], cI)
                 + _shape_xml(cup_shape, _COLORS[7], "cup") + '  </link>\n')
    for i in range(6):
        parts.append(
            f'  <joint name="{JOINT_NAMES[i]}" type="revolute">\n    <parent link="{LINK_NAMES[i]}"/>'
            f'<child link="{LINK_NAMES[i + 1]}"/>\n    {_origin(origins[i])}<axis xyz="0 0 1"/>\n'
            f'    <limit lower="{_f(arm.q_min[i])}" upper="{_f(arm.q_max[i])}" '
            f'effort="{_f(profile.servo.tau_max[i])}" velocity="{_f(arm.v_max[i])}"/>'
            f'<dynamics damping="0" friction="0"/>\n  </joint>\n')
    parts.append(f'  <joint name="suction_point" type="fixed">\n    <parent link="link6"/><child link="cup"/>\n'
                 f'    {_origin(origins[6])}\n  </joint>\n</robot>\n')
    return "".join(parts)


#: The URDF of the default arm with the nominal profile, shipped for viewers and other tools
#: (regenerate with ``python -m twin.urdf > twin/desk_arm.urdf``; a test checks it is current).
SHIPPED_URDF = "desk_arm.urdf"


def shipped_urdf() -> str:
    """Text of the shipped ``twin/desk_arm.urdf`` (package data, read with importlib.resources)."""
    from importlib import resources

    return (resources.files("twin") / SHIPPED_URDF).read_text(encoding="utf-8")


if __name__ == "__main__":  # pragma: no cover
    from planner.arm import DEFAULT_ARM

    from .profile import load_profile

    print(arm_urdf(DEFAULT_ARM, load_profile("nominal")), end="")
