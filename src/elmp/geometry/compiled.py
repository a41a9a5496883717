"""Compiled (numba) geometry kernels shared by the planning checker and point sampling.

The exact SDFs of ``elmp.geometry.sdf`` written per point, for loops where a batched tensor
evaluation would be memory-bound or dominated by call overhead.
"""

from __future__ import annotations

import math

import numpy as np

try:  # numba is a hard dependency; the guard only keeps import errors readable
    import numba
except ImportError as e:  # pragma: no cover
    raise ImportError("elmp needs numba: pip install numba") from e

from elmp.geometry.primitives import Box, Cylinder, Sphere

_NJ = numba.njit(cache=True, fastmath=False, nogil=True)


@_NJ
def _box_sd(px, py, pz, hx, hy, hz):
    qx, qy, qz = abs(px) - hx, abs(py) - hy, abs(pz) - hz
    ox, oy, oz = max(qx, 0.0), max(qy, 0.0), max(qz, 0.0)
    return math.sqrt(ox * ox + oy * oy + oz * oz) + min(max(qx, max(qy, qz)), 0.0)


@_NJ
def _cyl_sd(px, py, pz, r, hh):
    qa = math.sqrt(px * px + py * py) - r
    qb = abs(pz) - hh
    oa, ob = max(qa, 0.0), max(qb, 0.0)
    return math.sqrt(oa * oa + ob * ob) + min(max(qa, qb), 0.0)


@_NJ
def _box_dist(j, dx, dy, dz, box_R, box_h):
    """Signed distance to box j of a point at offset (dx, dy, dz) from its centre (world axes)."""
    R = box_R[j]
    lx = R[0, 0] * dx + R[1, 0] * dy + R[2, 0] * dz
    ly = R[0, 1] * dx + R[1, 1] * dy + R[2, 1] * dz
    lz = R[0, 2] * dx + R[1, 2] * dy + R[2, 2] * dz
    return _box_sd(lx, ly, lz, box_h[j, 0], box_h[j, 1], box_h[j, 2])


@_NJ
def _cyl_dist(j, dx, dy, dz, cyl_R, cyl_rh):
    """Signed distance to cylinder j of a point at offset (dx, dy, dz) from its centre."""
    R = cyl_R[j]
    lx = R[0, 0] * dx + R[1, 0] * dy + R[2, 0] * dz
    ly = R[0, 1] * dx + R[1, 1] * dy + R[2, 1] * dz
    lz = R[0, 2] * dx + R[1, 2] * dy + R[2, 2] * dz
    return _cyl_sd(lx, ly, lz, cyl_rh[j, 0], cyl_rh[j, 1])


def scene_arrays(scene):
    """A scene (or a list of primitives) as the tuple of arrays the kernels take:
    (box_R, box_c, box_h, box_bound, cyl_R, cyl_c, cyl_rh, cyl_bound, sph_c, sph_r)."""
    obstacles = () if scene is None else tuple(scene.obstacles if hasattr(scene, "obstacles") else scene)
    boxes = [o for o in obstacles if isinstance(o, Box) and not o.is_padding] if obstacles else []
    cyls = [o for o in obstacles if isinstance(o, Cylinder) and not o.is_padding] if obstacles else []
    sphs = [o for o in obstacles if isinstance(o, Sphere) and not o.is_padding] if obstacles else []

    def stack(xs, shape):
        return np.array(xs, dtype=np.float64).reshape((-1,) + shape)

    return (
        stack([o.T[:3, :3] for o in boxes], (3, 3)),
        stack([o.center for o in boxes], (3,)),
        stack([o.half_extents for o in boxes], (3,)),
        stack([o.bounding_radius for o in boxes], ()),
        stack([o.T[:3, :3] for o in cyls], (3, 3)),
        stack([o.center for o in cyls], (3,)),
        stack([(o.radius, o.height / 2) for o in cyls], (2,)),
        stack([o.bounding_radius for o in cyls], ()),
        stack([o.center for o in sphs], (3,)),
        stack([o.radius for o in sphs], ()),
    )


@_NJ
def _hidden_free(pts, box_R, box_c, box_h, box_b, cyl_R, cyl_c, cyl_rh, cyl_b, sph_c, sph_r, depth):
    out = np.ones(pts.shape[0], dtype=np.bool_)
    for n in range(pts.shape[0]):
        x, y, z = pts[n, 0], pts[n, 1], pts[n, 2]
        for j in range(box_c.shape[0]):
            dx, dy, dz = x - box_c[j, 0], y - box_c[j, 1], z - box_c[j, 2]
            if dx * dx + dy * dy + dz * dz > box_b[j] * box_b[j]:
                continue
            if _box_dist(j, dx, dy, dz, box_R, box_h) <= -depth:
                out[n] = False
                break
        if not out[n]:
            continue
        for j in range(cyl_c.shape[0]):
            dx, dy, dz = x - cyl_c[j, 0], y - cyl_c[j, 1], z - cyl_c[j, 2]
            if dx * dx + dy * dy + dz * dz > cyl_b[j] * cyl_b[j]:
                continue
            if _cyl_dist(j, dx, dy, dz, cyl_R, cyl_rh) <= -depth:
                out[n] = False
                break
        if not out[n]:
            continue
        for j in range(sph_c.shape[0]):
            dx, dy, dz = x - sph_c[j, 0], y - sph_c[j, 1], z - sph_c[j, 2]
            if math.sqrt(dx * dx + dy * dy + dz * dz) - sph_r[j] <= -depth:
                out[n] = False
                break
    return out


def hidden_free(points, arrays, depth: float = 1e-3) -> np.ndarray:
    """(N,) bool: point n lies inside no primitive by ``depth`` or more."""
    return _hidden_free(np.ascontiguousarray(points, dtype=np.float64), *arrays, float(depth))
