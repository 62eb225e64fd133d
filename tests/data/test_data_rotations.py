"""The SciPy-based rotations equal the hand-written formulas they replaced (within 1e-9).

The oracles below are the elementary-rotation products posehmm used before
``scipy.spatial.transform.Rotation``: every axis string a reader can produce (ASF ``dof`` lines
and BVH ``CHANNELS``: any 1 to 3 distinct axes in any order; ASF ``axis`` orders: the six
permutations) is checked on random angles, in degrees and radians.
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from posehmm.data.heading import euler_asf_to_matrix, matrix_to_euler_asf
from posehmm.data.rotations import (axis_frame, fixed_axis_angles, fixed_axis_rotations, matrices_to_euler,
                                    rotation_matrices)

TOL = 1e-9
PERMUTATIONS = ["".join(p) for p in itertools.permutations("xyz")]
READER_AXES = ["".join(p) for n in (1, 2, 3) for p in itertools.permutations("xyz", n)]


def _elementary(axis: str, theta: np.ndarray) -> np.ndarray:
    c, s = np.cos(theta), np.sin(theta)
    one, zero = np.ones_like(theta), np.zeros_like(theta)
    rows = {"x": (one, zero, zero, zero, c, -s, zero, s, c),
            "y": (c, zero, s, zero, one, zero, -s, zero, c),
            "z": (c, -s, zero, s, c, zero, zero, zero, one)}[axis]
    return np.stack(rows, axis=-1).reshape(theta.shape + (3, 3))


def old_rotation_matrices(a: np.ndarray, axes: str, degrees: bool = True) -> np.ndarray:
    a = np.deg2rad(a) if degrees else a
    out = np.broadcast_to(np.eye(3), a.shape[:-1] + (3, 3))
    for k, ch in enumerate(axes):
        out = out @ _elementary(ch, a[..., k])
    return out


def old_matrices_to_euler(r: np.ndarray, axes: str) -> np.ndarray:
    i, j, k = ("xyz".index(ch) for ch in axes)
    sign = 1.0 if (j - i) % 3 == 1 else -1.0
    b = np.arcsin(np.clip(sign * r[..., i, k], -1.0, 1.0))
    a = np.arctan2(-sign * r[..., j, k], r[..., k, k])
    c = np.arctan2(-sign * r[..., i, j], r[..., i, i])
    return np.rad2deg(np.stack([a, b, c], axis=-1))


def old_axis_frame(angles, order: str, degrees: bool) -> np.ndarray:
    out = np.eye(3)
    for ch in order:
        theta = angles["XYZ".index(ch)]
        theta = math.radians(theta) if degrees else theta
        out = _elementary(ch.lower(), np.asarray(theta)) @ out
    return out


def old_euler_asf_to_matrix(rx, ry, rz) -> np.ndarray:
    a, b, c = (np.deg2rad(v) for v in (rx, ry, rz))
    return _elementary("z", c) @ _elementary("y", b) @ _elementary("x", a)


def _angles(rng, n: int, cols: int) -> np.ndarray:
    a = rng.uniform(-180.0, 180.0, (n, cols))
    if cols == 3:
        a[:, 1] = rng.uniform(-89.0, 89.0, n)  # away from gimbal lock
    return a


@pytest.mark.parametrize("axes", READER_AXES)
@pytest.mark.parametrize("degrees", [True, False])
def test_rotation_matrices_equal_the_elementary_products(axes, degrees):
    rng = np.random.default_rng(len(axes) * 7 + degrees)
    a = _angles(rng, 500, len(axes))
    if not degrees:
        a = np.deg2rad(a)
    for ax in (axes, axes.upper()):
        np.testing.assert_allclose(rotation_matrices(a, ax, degrees=degrees), old_rotation_matrices(a, axes, degrees),
                                   rtol=0, atol=TOL)
    # Any batch shape, and one angle vector alone.
    np.testing.assert_allclose(rotation_matrices(a.reshape(50, 10, -1), axes, degrees=degrees),
                               old_rotation_matrices(a, axes, degrees).reshape(50, 10, 3, 3), rtol=0, atol=TOL)
    assert rotation_matrices(a[0], axes, degrees=degrees).shape == (3, 3)


@pytest.mark.parametrize("axes", ["xx", "zyxz", "xyzxyz", "yyy"])
def test_rotation_matrices_any_axis_string(axes):
    a = _angles(np.random.default_rng(3), 100, len(axes))
    np.testing.assert_allclose(rotation_matrices(a, axes), old_rotation_matrices(a, axes), rtol=0, atol=TOL)
    assert rotation_matrices(np.zeros((4, 0)), "").shape == (4, 3, 3)


@pytest.mark.parametrize("axes", PERMUTATIONS)
def test_matrices_to_euler_equals_the_old_formula(axes):
    rng = np.random.default_rng(11)
    a = _angles(rng, 500, 3)
    r = old_rotation_matrices(a, axes)
    np.testing.assert_allclose(matrices_to_euler(r, axes), old_matrices_to_euler(r, axes), rtol=0, atol=TOL)
    np.testing.assert_allclose(matrices_to_euler(r, axes), a, rtol=0, atol=TOL)
    np.testing.assert_allclose(matrices_to_euler(r, axes, degrees=False), np.deg2rad(a), rtol=0, atol=TOL)


@pytest.mark.parametrize("axes", PERMUTATIONS)
def test_gimbal_lock_puts_the_rotation_in_the_first_angle(axes):
    a = _angles(np.random.default_rng(5), 50, 3)
    a[:, 1] = np.where(np.arange(50) % 2, 90.0, -90.0)
    r = old_rotation_matrices(a, axes)
    back = matrices_to_euler(r, axes)          # no warning (pytest turns warnings into errors)
    np.testing.assert_allclose(back[:, 2], 0.0, atol=TOL)
    np.testing.assert_allclose(old_rotation_matrices(back, axes), r, rtol=0, atol=1e-12)


@pytest.mark.parametrize("order", PERMUTATIONS)
@pytest.mark.parametrize("degrees", [True, False])
def test_axis_frame_equals_the_fixed_axis_product(order, degrees):
    rng = np.random.default_rng(17)
    for _ in range(50):
        angles = tuple(rng.uniform(-180, 180, 3) if degrees else rng.uniform(-math.pi, math.pi, 3))
        np.testing.assert_allclose(axis_frame(angles, order.upper(), degrees=degrees),
                                   old_axis_frame(angles, order.upper(), degrees), rtol=0, atol=TOL)
    np.testing.assert_array_equal(axis_frame((0.0, 0.0, 0.0), order), np.eye(3))


@pytest.mark.parametrize("order", PERMUTATIONS)
def test_fixed_axis_rotations_and_their_inverse(order):
    rng = np.random.default_rng(23)
    a = rng.uniform(-180.0, 180.0, (300, 3))
    mid = "xyz".index(order[1])
    a[:, mid] = rng.uniform(-89.0, 89.0, 300)
    expected = np.stack([old_axis_frame(tuple(v), order.upper(), True) for v in a])
    r = fixed_axis_rotations(a, order)
    np.testing.assert_allclose(r, expected, rtol=0, atol=TOL)
    # ASF fixed axes, first applied first == the moving-axis product in reverse order.
    rev = order[::-1]
    np.testing.assert_allclose(r, old_rotation_matrices(a[:, ["xyz".index(ch) for ch in rev]], rev), rtol=0, atol=TOL)
    np.testing.assert_allclose(fixed_axis_angles(r, order), a, rtol=0, atol=TOL)


def test_asf_root_euler_equals_the_old_formula():
    rng = np.random.default_rng(29)
    rx, rz = rng.uniform(-180, 180, (2, 1000))
    ry = rng.uniform(-89.9, 89.9, 1000)
    m = old_euler_asf_to_matrix(rx, ry, rz)
    np.testing.assert_allclose(euler_asf_to_matrix(rx, ry, rz), m, rtol=0, atol=TOL)
    old = (np.rad2deg(np.arctan2(m[:, 2, 1], m[:, 2, 2])), np.rad2deg(np.arcsin(np.clip(-m[:, 2, 0], -1, 1))),
           np.rad2deg(np.arctan2(m[:, 1, 0], m[:, 0, 0])))
    for new, ref, true in zip(matrix_to_euler_asf(m), old, (rx, ry, rz)):
        np.testing.assert_allclose(new, ref, rtol=0, atol=1e-8)  # arcsin of the old formula: ~1e-9 near +-90
        np.testing.assert_allclose(new, true, rtol=0, atol=1e-8)
