"""Independent helpers for the tests: brute-force occlusion and the sensor model pair by pair."""

import numpy as np


def segment_blocked(origin, target, triangles, tol=1e-6) -> bool:
    """Independent occlusion test (Moller-Trumbore in float64 over every triangle)."""
    d = target - origin
    length = np.linalg.norm(d)
    d = d / length
    v0, v1, v2 = triangles[:, 0], triangles[:, 1], triangles[:, 2]
    e1, e2 = v1 - v0, v2 - v0
    p = np.cross(d, e2)
    det = np.einsum("ij,ij->i", e1, p)
    ok = np.abs(det) > 1e-12
    inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
    s = origin - v0
    u = np.einsum("ij,ij->i", s, p) * inv
    q = np.cross(s, e1)
    v = (q @ d) * inv
    t = np.einsum("ij,ij->i", e2, q) * inv
    hit = ok & (u >= -1e-9) & (v >= -1e-9) & (u + v <= 1 + 1e-9) & (t > 1e-9)
    return bool((hit & (t < length - tol)).any())


def truly_visible(camera, direction, point, normal, sensor, triangles) -> bool:
    """The sensor model evaluated pair by pair, with :func:`segment_blocked` for occlusion."""
    v = point - camera
    d = np.linalg.norm(v)
    if not sensor.d_min - 1e-9 <= d <= sensor.d_max + 1e-9:
        return False
    if np.dot(direction, v) / d < np.cos(np.radians(sensor.fov_deg / 2)) - 1e-9:
        return False
    if np.dot(normal, -v) / d < np.cos(np.radians(sensor.incidence_deg)) - 1e-9:
        return False
    return not segment_blocked(camera, point, triangles)
