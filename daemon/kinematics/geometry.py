"""Small batched rigid-body helpers shared by the kinematics (rotations, angles, nozzle frames)."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

F64 = NDArray[np.float64]


def transform(theta: float, d: float, a: float, alpha: float) -> F64:
    """One standard D-H link, Rz(θ)·Tz(d)·Tx(a)·Rx(α), as a 4×4 matrix."""
    ct, st = np.cos(theta), np.sin(theta)
    ca, sa = np.cos(alpha), np.sin(alpha)
    return np.array([[ct, -st * ca, st * sa, a * ct],
                     [st, ct * ca, -ct * sa, a * st],
                     [0.0, sa, ca, d],
                     [0.0, 0.0, 0.0, 1.0]])


def rz(angle: ArrayLike) -> F64:
    """Rotations about z, (..., 3, 3)."""
    a = np.asarray(angle, dtype=float)
    c, s = np.cos(a), np.sin(a)
    R = np.zeros((*a.shape, 3, 3))
    R[..., 0, 0], R[..., 0, 1] = c, -s
    R[..., 1, 0], R[..., 1, 1] = s, c
    R[..., 2, 2] = 1.0
    return R


def wrap_angle(a: ArrayLike) -> F64:
    """Angles into [−π, π] (nearest equivalent of 0)."""
    x = np.asarray(a, dtype=float)
    return x - (2 * np.pi) * np.round(x * (1.0 / (2 * np.pi)))


def rotation_angle(Ra: ArrayLike, Rb: ArrayLike) -> F64:
    """Angle of the rotation Raᵀ·Rb, robust near 0 (from the chord ‖Ra − Rb‖)."""
    A, B = np.asarray(Ra, dtype=float), np.asarray(Rb, dtype=float)
    chord = np.linalg.norm(A - B, axis=(-2, -1))  # = 2√2·sin(θ/2)
    return 2.0 * np.arcsin(np.clip(chord / (2.0 * np.sqrt(2.0)), 0.0, 1.0))


def angle_between(u: ArrayLike, v: ArrayLike) -> F64:
    """Angle between vectors along the last axis, accurate for small and large angles."""
    a, b = np.asarray(u, dtype=float), np.asarray(v, dtype=float)
    return np.arctan2(np.linalg.norm(np.cross(a, b), axis=-1), np.sum(a * b, axis=-1))


def unit(v: ArrayLike) -> F64:
    x = np.asarray(v, dtype=float)
    n = np.linalg.norm(x, axis=-1, keepdims=True)
    return x / np.where(n > 0, n, 1.0)


def least_per_group(groups: ArrayLike, values: ArrayLike) -> NDArray[np.int64]:
    """For each group present in ``groups`` (K,), in increasing order, the index of its smallest
    value (the first such index where several are equal)."""
    g = np.asarray(groups)
    order = np.lexsort((np.asarray(values), g))
    sorted_g = g[order]
    first = np.ones(len(order), dtype=bool)
    first[1:] = sorted_g[1:] != sorted_g[:-1]
    return order[first]


def roll_reference(x: ArrayLike) -> tuple[F64, F64]:
    """Two unit vectors e1, e2 perpendicular to the axis x, e1 horizontal (e1 = ẑ × x normalised,
    or ŷ where x is vertical), e2 = x × e1. Roll angle 0 puts the nozzle's y axis on e1."""
    xv = unit(x)
    e1 = np.cross(np.array([0.0, 0.0, 1.0]), xv)
    n = np.linalg.norm(e1, axis=-1, keepdims=True)
    fallback = np.broadcast_to(np.array([0.0, 1.0, 0.0]), e1.shape)
    e1 = np.where(n > 1e-9, e1 / np.where(n > 1e-9, n, 1.0), fallback)
    e2 = np.cross(xv, e1)
    return e1, e2


def matrix_from_axis_roll(position: ArrayLike, direction: ArrayLike, roll: ArrayLike) -> F64:
    """Nozzle poses (N, 4, 4): x = spray axis, y = e1·cos r + e2·sin r, z = x × y."""
    p = np.atleast_2d(np.asarray(position, dtype=float))
    x = unit(np.atleast_2d(direction))
    r = np.asarray(roll, dtype=float).reshape(-1)
    e1, e2 = roll_reference(x)
    y = e1 * np.cos(r)[:, None] + e2 * np.sin(r)[:, None]
    z = np.cross(x, y)
    T = np.zeros((p.shape[0], 4, 4))
    T[:, :3, 0], T[:, :3, 1], T[:, :3, 2], T[:, :3, 3] = x, y, z, p
    T[:, 3, 3] = 1.0
    return T


def roll_of(R: ArrayLike) -> F64:
    """The roll angle (see :func:`matrix_from_axis_roll`) of nozzle rotations (..., 3, 3)."""
    Rm = np.asarray(R, dtype=float)
    e1, e2 = roll_reference(Rm[..., :, 0])
    y = Rm[..., :, 1]
    return np.arctan2(np.sum(y * e2, axis=-1), np.sum(y * e1, axis=-1))
