"""Batched forward kinematics, pose conversions and the geometric Jacobian.

Shapes: joint vectors are ``(N, 6)`` (a single ``(6,)`` is accepted and the
leading axis dropped again on return); homogeneous transforms ``(N, 4, 4)``;
poses ``(N, 6)`` as ``[x, y, z, rx, ry, rz]`` with X-Y'-Z' intrinsic Euler
angles, i.e. ``R = Rx(rx) @ Ry(ry) @ Rz(rz)`` (scipy's ``from_euler('XYZ')``).
"""
from __future__ import annotations

import numpy as np

from .arm import DEFAULT_ARM, N_JOINTS, ArmModel
from .errors import InputError


def as_batch(x, width: int, name: str) -> tuple[np.ndarray, bool]:
    """Return ``x`` as a float ``(N, width)`` array and whether it was a single row."""
    arr = np.asarray(x, dtype=float)
    single = arr.ndim == 1
    if single:
        arr = arr[None, :]
    if arr.ndim != 2 or arr.shape[1] != width:
        raise InputError(f"{name}: expected shape (N, {width}) or ({width},), got {np.shape(x)}")
    return arr, single


def dh_transforms(q: np.ndarray, arm: ArmModel = DEFAULT_ARM) -> np.ndarray:
    """Per-joint DH transforms ``T_{i-1,i}`` for ``q`` of shape ``(N, 6)`` -> ``(N, 6, 4, 4)``."""
    theta = q + arm.offset
    ct, st = np.cos(theta), np.sin(theta)
    ca, sa = np.cos(arm.alpha), np.sin(arm.alpha)
    n = q.shape[0]
    T = np.zeros((n, N_JOINTS, 4, 4))
    T[..., 0, 0] = ct
    T[..., 0, 1] = -st * ca
    T[..., 0, 2] = st * sa
    T[..., 0, 3] = arm.a * ct
    T[..., 1, 0] = st
    T[..., 1, 1] = ct * ca
    T[..., 1, 2] = -ct * sa
    T[..., 1, 3] = arm.a * st
    T[..., 2, 1] = sa
    T[..., 2, 2] = ca
    T[..., 2, 3] = arm.d
    T[..., 3, 3] = 1.0
    return T


def fk_frames(q, arm: ArmModel = DEFAULT_ARM) -> np.ndarray:
    """Base-frame transforms of frames 0..6 for joint vectors ``(N, 6)`` -> ``(N, 7, 4, 4)``."""
    qb, single = as_batch(q, N_JOINTS, "fk_frames(q)")
    local = dh_transforms(qb, arm)
    frames = np.empty((qb.shape[0], N_JOINTS + 1, 4, 4))
    frames[:, 0] = np.eye(4)
    for i in range(N_JOINTS):
        frames[:, i + 1] = frames[:, i] @ local[:, i]
    return frames[0] if single else frames


def fk(q, arm: ArmModel = DEFAULT_ARM) -> np.ndarray:
    """Suction-point transform for joint vectors ``(N, 6)`` -> ``(N, 4, 4)`` (or ``(4, 4)``)."""
    qb, single = as_batch(q, N_JOINTS, "fk(q)")
    local = dh_transforms(qb, arm)
    T = local[:, 0]
    for i in range(1, N_JOINTS):
        T = T @ local[:, i]
    return T[0] if single else T


def _rotations_last(ang: np.ndarray) -> np.ndarray:
    """Intrinsic X-Y'-Z' Euler angles ``(N, 3)`` -> rotation matrices laid out ``(3, 3, N)``.

    The pose index last, so each entry is one pass over N contiguous values (written the other way,
    every pass strides over 3 x 3 matrices and costs twice as much).
    """
    at = np.ascontiguousarray(ang.T)
    (cx, cy, cz), (sx, sy, sz) = np.cos(at), np.sin(at)
    R = np.empty((3, 3, ang.shape[0]))
    sxsy, cxsy = sx * sy, cx * sy
    R[0, 0] = cy * cz
    R[0, 1] = -cy * sz
    R[0, 2] = sy
    R[1, 0] = cx * sz + sxsy * cz
    R[1, 1] = cx * cz - sxsy * sz
    R[1, 2] = -sx * cy
    R[2, 0] = sx * sz - cxsy * cz
    R[2, 1] = sx * cz + cxsy * sz
    R[2, 2] = cx * cy
    return R


def euler_xyz_to_matrix(angles) -> np.ndarray:
    """Intrinsic X-Y'-Z' Euler angles ``(N, 3)`` -> rotation matrices ``(N, 3, 3)``."""
    ang, single = as_batch(angles, 3, "euler_xyz_to_matrix(angles)")
    R = np.ascontiguousarray(_rotations_last(ang).transpose(2, 0, 1))
    return R[0] if single else R


def matrix_to_euler_xyz(R) -> np.ndarray:
    """Rotation matrices ``(N, 3, 3)`` -> intrinsic X-Y'-Z' Euler angles ``(N, 3)``.

    At gimbal lock (``|ry| = pi/2``) ``rz`` is set to 0 and ``rx`` carries the
    whole rotation about the common axis.
    """
    Rb = np.asarray(R, dtype=float)
    single = Rb.ndim == 2
    if single:
        Rb = Rb[None]
    if Rb.ndim != 3 or Rb.shape[1:] != (3, 3):
        raise InputError(f"matrix_to_euler_xyz(R): expected shape (N, 3, 3), got {np.shape(R)}")
    cy = np.hypot(Rb[:, 0, 0], Rb[:, 0, 1])
    ry = np.arctan2(Rb[:, 0, 2], cy)
    locked = cy < 1e-12
    rx = np.where(locked, np.arctan2(Rb[:, 2, 1], Rb[:, 1, 1]), np.arctan2(-Rb[:, 1, 2], Rb[:, 2, 2]))
    rz = np.where(locked, 0.0, np.arctan2(-Rb[:, 0, 1], Rb[:, 0, 0]))
    out = np.stack([rx, ry, rz], axis=-1)
    return out[0] if single else out


def pose_to_matrix(pose) -> np.ndarray:
    """Poses ``[x, y, z, rx, ry, rz]`` ``(N, 6)`` -> homogeneous transforms ``(N, 4, 4)``."""
    p, single = as_batch(pose, 6, "pose_to_matrix(pose)")
    T = np.zeros((4, 4, p.shape[0]))
    T[:3, :3] = _rotations_last(p[:, 3:])
    T[:3, 3] = p[:, :3].T
    T[3, 3] = 1.0
    T = np.ascontiguousarray(T.transpose(2, 0, 1))
    return T[0] if single else T


def matrix_to_pose(T) -> np.ndarray:
    """Homogeneous transforms ``(N, 4, 4)`` -> poses ``[x, y, z, rx, ry, rz]`` ``(N, 6)``."""
    Tb = np.asarray(T, dtype=float)
    single = Tb.ndim == 2
    if single:
        Tb = Tb[None]
    if Tb.ndim != 3 or Tb.shape[1:] != (4, 4):
        raise InputError(f"matrix_to_pose(T): expected shape (N, 4, 4), got {np.shape(T)}")
    out = np.concatenate([Tb[:, :3, 3], matrix_to_euler_xyz(Tb[:, :3, :3])], axis=1)
    return out[0] if single else out


def as_transforms(poses, name: str = "poses") -> tuple[np.ndarray, bool]:
    """Accept ``(N, 4, 4)``/``(4, 4)`` transforms or ``(N, 6)``/``(6,)`` poses; return ``(N, 4, 4)``."""
    arr = np.asarray(poses, dtype=float)
    if arr.shape[-2:] == (4, 4) and arr.ndim in (2, 3):
        single = arr.ndim == 2
        return (arr[None] if single else arr), single
    if arr.ndim in (1, 2) and arr.shape[-1] == 6:
        single = arr.ndim == 1
        T = pose_to_matrix(arr)
        return (T[None] if single else T), single
    raise InputError(f"{name}: expected (N, 4, 4) transforms or (N, 6) poses, got shape {arr.shape}")


def jacobian(q, arm: ArmModel = DEFAULT_ARM) -> np.ndarray:
    """Geometric Jacobian at the suction point, base frame: ``(N, 6)`` -> ``(N, 6, 6)``.

    Rows 0-2 map joint rates to linear velocity (m/s), rows 3-5 to angular
    velocity (rad/s): ``[v; w] = J @ qdot``.
    """
    qb, single = as_batch(q, N_JOINTS, "jacobian(q)")
    frames = fk_frames(qb, arm)
    p_end = frames[:, -1, :3, 3]
    z = frames[:, :-1, :3, 2]  # axis of joint i is z of frame i-1
    o = frames[:, :-1, :3, 3]
    J = np.empty((qb.shape[0], 6, N_JOINTS))
    J[:, :3, :] = np.cross(z, p_end[:, None, :] - o).transpose(0, 2, 1)
    J[:, 3:, :] = z.transpose(0, 2, 1)
    return J[0] if single else J
