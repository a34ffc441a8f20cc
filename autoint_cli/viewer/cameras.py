"""Cameras of the viewer: the browser's camera as a camera-to-world, frame sizes, paths.

viser reports a camera as ``wxyz`` (the rotation camera → world, OpenCV axes: x right, y down,
looks along +z), ``position`` and a vertical ``fov`` in radians; this package's poses are
camera-to-world [4, 4] in OpenGL axes (x right, y up, looks along −z), so the two differ by a
flip of the camera's y and z axes.
"""

from __future__ import annotations

import math

import numpy as np

from ..data.scene import Intrinsics

CV_TO_GL = np.diag([1.0, -1.0, -1.0])  # OpenCV camera axes → OpenGL camera axes


def quaternion_matrix(wxyz) -> np.ndarray:
    """Rotation [3, 3] of a unit quaternion (w, x, y, z).

    Example::

        quaternion_matrix([1, 0, 0, 0])  # identity
    """
    w, x, y, z = np.asarray(wxyz, np.float64) / np.linalg.norm(wxyz)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def matrix_quaternion(rot: np.ndarray) -> np.ndarray:
    """Unit quaternion (w, x, y, z) [4] of a rotation [3, 3] (w ≥ 0)."""
    r = np.asarray(rot, np.float64)
    trace = np.trace(r)
    if trace > 0:
        s = 2.0 * math.sqrt(trace + 1.0)
        q = [s / 4, (r[2, 1] - r[1, 2]) / s, (r[0, 2] - r[2, 0]) / s, (r[1, 0] - r[0, 1]) / s]
    else:
        i = int(np.argmax(np.diag(r)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * math.sqrt(1.0 + r[i, i] - r[j, j] - r[k, k])
        q = [0.0] * 4
        q[0] = (r[k, j] - r[j, k]) / s
        q[1 + i] = s / 4
        q[1 + j] = (r[j, i] + r[i, j]) / s
        q[1 + k] = (r[k, i] + r[i, k]) / s
    q = np.asarray(q)
    return q * (1 if q[0] >= 0 else -1) / np.linalg.norm(q)


def viser_to_c2w(wxyz, position) -> np.ndarray:
    """Camera-to-world [4, 4] float64 (OpenGL axes) of a viser camera (OpenCV axes).

    Example::

        viser_to_c2w([1, 0, 0, 0], [0, 0, 0])[:3, 2]  # array([0., 0., 1.]): looks along +z
    """
    c2w = np.eye(4)
    c2w[:3, :3] = quaternion_matrix(wxyz) @ CV_TO_GL
    c2w[:3, 3] = position
    return c2w


def c2w_to_viser(c2w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(wxyz [4], position [3]) of a camera-to-world [4, 4] (OpenGL axes): `viser_to_c2w`'s
    inverse."""
    c2w = np.asarray(c2w, np.float64)
    return matrix_quaternion(c2w[:3, :3] @ CV_TO_GL), c2w[:3, 3].copy()


def fov_intrinsics(fov: float, height: int, width: int) -> Intrinsics:
    """Pinhole intrinsics [height × width] of a vertical field of view ``fov`` (radians), square
    pixels and the principal point at the centre (as nerfstudio's camera paths)."""
    focal = (height / 2.0) / math.tan(fov / 2.0)
    return Intrinsics(focal, focal, width / 2.0, height / 2.0, height, width)


def vertical_fov(k: Intrinsics) -> float:
    """The vertical field of view (radians) of intrinsics ``k``."""
    return 2.0 * math.atan(k.height / (2.0 * k.focal_y))


def frame_size(short: int, aspect: float) -> tuple[int, int]:
    """(height, width) with ``short`` pixels on the short side at ``aspect`` = width / height."""
    short = max(1, int(short))
    if aspect >= 1:
        return short, max(1, round(short * aspect))
    return max(1, round(short / aspect)), short


def preview_short_side(
    seconds_per_ray: float, aspect: float, budget: float, low: int, high: int
) -> int:
    """The short side (pixels, in ``low``..``high``) whose frame renders in ``budget`` seconds
    at ``seconds_per_ray`` (measured on earlier frames)."""
    if seconds_per_ray <= 0:
        return high
    rays = budget / seconds_per_ray
    long_over_short = max(aspect, 1 / aspect)
    return int(min(high, max(low, math.sqrt(rays / long_over_short))))


def scene_up(poses: np.ndarray) -> np.ndarray:
    """The world's up direction [3] that a scene's cameras [n, 4, 4] (OpenGL axes) share: the
    mean of their up axes, unit length (+z where they cancel out)."""
    up = np.asarray(poses)[:, :3, 1].mean(0)
    norm = np.linalg.norm(up)
    return up / norm if norm > 1e-6 else np.array([0.0, 0.0, 1.0])


def interpolate_path(keyframes: list[np.ndarray], frames: int) -> np.ndarray:
    """``frames`` camera-to-world poses [frames, 4, 4] through the keyframes [4, 4] in order:
    positions along a Catmull–Rom spline, rotations by spherical interpolation.

    Example::

        interpolate_path([np.eye(4), moved], 24)  # 24 poses from the first to the second
    """
    keys = [np.asarray(k, np.float64) for k in keyframes]
    if not keys:
        raise ValueError("interpolate_path: no keyframes")
    if len(keys) == 1 or frames == 1:
        return np.stack([keys[0]] * frames)
    positions = np.stack([k[:3, 3] for k in keys])
    quats = [matrix_quaternion(k[:3, :3]) for k in keys]
    out = []
    for s in np.linspace(0.0, len(keys) - 1, frames):
        i = min(int(s), len(keys) - 2)
        u = s - i
        p = [positions[max(i - 1, 0)], positions[i], positions[i + 1]]
        p.append(positions[min(i + 2, len(keys) - 1)])
        pose = np.eye(4)
        pose[:3, 3] = _catmull_rom(*p, u)
        pose[:3, :3] = quaternion_matrix(_slerp(quats[i], quats[i + 1], u))
        out.append(pose)
    return np.stack(out)


def _catmull_rom(p0, p1, p2, p3, u: float) -> np.ndarray:
    return 0.5 * (
        2 * p1
        + (p2 - p0) * u
        + (2 * p0 - 5 * p1 + 4 * p2 - p3) * u**2
        + (3 * p1 - p0 - 3 * p2 + p3) * u**3
    )


def _slerp(q0: np.ndarray, q1: np.ndarray, u: float) -> np.ndarray:
    dot = float(np.dot(q0, q1))
    if dot < 0:
        q1, dot = -q1, -dot
    if dot > 0.9995:
        q = q0 + u * (q1 - q0)
        return q / np.linalg.norm(q)
    theta = math.acos(dot)
    return (math.sin((1 - u) * theta) * q0 + math.sin(u * theta) * q1) / math.sin(theta)
