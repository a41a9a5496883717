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


#: every kernel's decorator. numba's on-disk cache keys a function on its own source file: a kernel
#: that calls one of another file (``robot.compiled._fk`` from the sphere checker, the clearance
#: projection and the numpy policy step) keeps its compiled copy of that callee until its own file
#: changes — after editing a shared kernel, delete the ``__pycache__/*.nbi|*.nbc`` files (an install
#: rewrites every file, so it does)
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
    (box_R, box_c, box_h, box_bound, cyl_R, cyl_c, cyl_rh, cyl_bound, sph_c, sph_r, *cloud), the
    cloud part being :func:`grid_arrays` of the scene's point cloud (no points when it has none)."""
    cloud = getattr(scene, "cloud", None)
    grid = empty_grid() if cloud is None else cloud.grid
    obstacles = () if scene is None else tuple(scene.obstacles if hasattr(scene, "obstacles") else scene)
    # by the primitives' ``type`` tags (this module sits below elmp.geometry.primitives, which imports it)
    boxes = [o for o in obstacles if o.type == "box" and not o.is_padding]
    cyls = [o for o in obstacles if o.type == "cylinder" and not o.is_padding]
    sphs = [o for o in obstacles if o.type == "sphere" and not o.is_padding]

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
        *grid,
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
    return _hidden_free(np.ascontiguousarray(points, dtype=np.float64), *arrays[:10], float(depth))


# ---------------------------------------------------------------------------- point clouds
#: cloud clearances beyond this (m) are reported as this lower bound (elmp.geometry.cloud)
CLOUD_CAP = 0.10


def cell_sort(points: np.ndarray, h: float, lo: np.ndarray | None = None) -> tuple:
    """points (N, 3) binned into cubic cells of side ``h`` from corner ``lo`` (default: just below
    the points' minimum) -> (lo (3,), dims (3,) int64, start (C+1,) int64, order (N,) int64): the
    points of cell ``(i * dims[1] + j) * dims[2] + k`` are ``points[order[start[cell]:start[cell+1]]]``."""
    points = np.asarray(points, dtype=np.float64)
    lo = points.min(0) - 1e-6 if lo is None else np.asarray(lo, dtype=np.float64)
    ext = points.max(0) + 1e-6 - lo
    dims = np.maximum(np.ceil(ext / h).astype(np.int64), 1)
    ijk = np.minimum(((points - lo) / h).astype(np.int64), dims - 1)
    cell = (ijk[:, 0] * dims[1] + ijk[:, 1]) * dims[2] + ijk[:, 2]
    order = np.argsort(cell, kind="stable")
    counts = np.bincount(cell, minlength=int(np.prod(dims)))
    start = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    return lo.astype(np.float64), dims, start, order.astype(np.int64)


def grid_arrays(points: np.ndarray, radius: float, max_cells: int = 4_000_000) -> tuple:
    """points (N, 3), point radius -> (lo (3,), h (1,), dims (3,) int64, start (C+1,) int64,
    sorted points (N, 3), free (C,) lower bound per cell on the distance to any point, radius (1,)).
    Cells of 3 cm (larger when the cloud's box would need more than ``max_cells``)."""
    from scipy.ndimage import distance_transform_edt

    lo = points.min(0) - 1e-6
    ext = points.max(0) + 1e-6 - lo
    h = max(0.03, float(np.cbrt(np.prod(np.maximum(ext, 0.03)) / max_cells)))
    lo, dims, start, order = cell_sort(points, h, lo)
    occ = (np.diff(start) > 0).reshape(tuple(dims))
    edt = distance_transform_edt(~occ) if (~occ).any() else np.zeros(occ.shape)
    free = np.maximum(edt - math.sqrt(3.0), 0.0).reshape(-1) * h
    return (lo.astype(np.float64), np.array([h]), dims, start, np.ascontiguousarray(points[order]),
            free.astype(np.float64), np.array([float(radius)]))  # fmt: skip


def empty_grid() -> tuple:
    """The lookup arrays of a scene without a cloud (no points: the kernels skip it)."""
    return (np.zeros(3), np.array([1.0]), np.ones(3, dtype=np.int64), np.zeros(2, dtype=np.int64),
            np.zeros((0, 3)), np.zeros(1), np.zeros(1))  # fmt: skip


@_NJ
def _box_gap(x, lo, hi):
    """Distance from x to the axis-aligned box [lo, hi] along one axis (0 inside)."""
    if x < lo:
        return lo - x
    if x > hi:
        return x - hi
    return 0.0


@_NJ
def grid_nearest(x, y, z, ub, lo, h, dims, base, start, pts):  # pragma: no cover - compiled
    """The nearest of the cell-sorted points ``pts`` (:func:`cell_sort`; this grid's cells at
    ``start[base:]``) to (x, y, z) closer than ``ub`` -> (its index into pts, squared distance), or
    (-1, ub²) when none is. Exact: shells of cells around the query's (clamped) cell, until every
    unvisited cell lies farther than the best point found."""
    nx, ny, nz = dims[0], dims[1], dims[2]
    ix = min(max(int(math.floor((x - lo[0]) / h)), 0), nx - 1)
    iy = min(max(int(math.floor((y - lo[1]) / h)), 0), ny - 1)
    iz = min(max(int(math.floor((z - lo[2]) / h)), 0), nz - 1)
    d2, best = ub * ub, -1
    K = int(math.ceil(ub / h)) + 1
    for k in range(K + 1):
        for i in range(max(ix - k, 0), min(ix + k, nx - 1) + 1):
            for j in range(max(iy - k, 0), min(iy + k, ny - 1) + 1):
                on_face = abs(i - ix) == k or abs(j - iy) == k
                step = 1 if on_face else max(2 * k, 1)
                for kk in range(-k, k + 1, step):
                    kz = iz + kk
                    if kz < 0 or kz >= nz:
                        continue
                    bx = _box_gap(x, lo[0] + i * h, lo[0] + (i + 1) * h)
                    by = _box_gap(y, lo[1] + j * h, lo[1] + (j + 1) * h)
                    bz = _box_gap(z, lo[2] + kz * h, lo[2] + (kz + 1) * h)
                    if bx * bx + by * by + bz * bz >= d2:
                        continue
                    cell = base + (i * ny + j) * nz + kz
                    for p in range(start[cell], start[cell + 1]):
                        dx, dy, dz = x - pts[p, 0], y - pts[p, 1], z - pts[p, 2]
                        e = dx * dx + dy * dy + dz * dz
                        if e < d2:
                            d2, best = e, p
        # a cell beyond shell k differs from the home cell by more than k along some axis, and the
        # query lies in the home cell's slab of that axis (or beyond the grid's face): >= k h away
        if d2 <= (k * h) * (k * h):
            break
    return best, d2


@_NJ
def cloud_min(c, rad, lo, h_arr, dims, start, pts, free, prad_arr, stop_below):
    """min over spheres (centres c (M,3), radii rad (M,)) of (distance to the cloud − radius −
    point radius), exact below CLOUD_CAP, else the lower bound CLOUD_CAP; returns early below stop_below."""
    best = CLOUD_CAP
    if pts.shape[0] == 0:
        return 1e9
    h, prad = h_arr[0], prad_arr[0]
    nx, ny, nz = dims[0], dims[1], dims[2]
    for m in range(c.shape[0]):
        x, y, z, r = c[m, 0], c[m, 1], c[m, 2], rad[m]
        # a lower bound first: outside the grid, the distance to its box; inside, the cell's bound
        gx = _box_gap(x, lo[0], lo[0] + nx * h)
        gy = _box_gap(y, lo[1], lo[1] + ny * h)
        gz = _box_gap(z, lo[2], lo[2] + nz * h)
        ix = min(max(int(math.floor((x - lo[0]) / h)), 0), nx - 1)
        iy = min(max(int(math.floor((y - lo[1]) / h)), 0), ny - 1)
        iz = min(max(int(math.floor((z - lo[2]) / h)), 0), nz - 1)
        outside = math.sqrt(gx * gx + gy * gy + gz * gz)
        low = outside if outside > 0.0 else free[(ix * ny + iy) * nz + iz]
        if low - r - prad >= best:
            continue
        lim = best + r + prad  # a point farther than this cannot lower best
        _, d2 = grid_nearest(x, y, z, lim, lo, h, dims, 0, start, pts)
        d = math.sqrt(d2) - r - prad
        if d < best:
            best = d
            if best < stop_below:
                return best
    return best


@_NJ
def _box_surface_points(u, counts, box_R, box_c, box_h):  # pragma: no cover - compiled
    n = u.shape[0]
    out = np.empty((n, 3))
    k = 0
    for j in range(counts.shape[0]):
        h = box_h[j]
        a0, a1, a2 = h[1] * h[2], h[0] * h[2], h[0] * h[1]  # one face's area / 4, normal to x, y, z
        tot = a0 + a1 + a2
        for _ in range(counts[j]):
            t = u[k, 0] * 2.0 * tot
            local = np.empty(3)
            if t < 2.0 * a0:
                axis, sign = 0, 1.0 if t < a0 else -1.0
            elif t < 2.0 * (a0 + a1):
                axis, sign = 1, 1.0 if t < 2.0 * a0 + a1 else -1.0
            else:
                axis, sign = 2, 1.0 if t < 2.0 * (a0 + a1) + a2 else -1.0
            o1, o2 = (axis + 1) % 3, (axis + 2) % 3
            local[axis] = sign * h[axis]
            local[o1] = (2.0 * u[k, 1] - 1.0) * h[o1]
            local[o2] = (2.0 * u[k, 2] - 1.0) * h[o2]
            R = box_R[j]
            for i in range(3):
                out[k, i] = box_c[j, i] + R[i, 0] * local[0] + R[i, 1] * local[1] + R[i, 2] * local[2]
            k += 1
    return out


def box_surface_points(boxes, counts, rng: np.random.Generator) -> np.ndarray:
    """``counts[j]`` points uniform by area on the surface of each box (parent frame), box after
    box: a face with probability ∝ its area, a uniform point on it, the box's pose."""
    counts = np.asarray(counts, dtype=np.int64)
    u = rng.random((int(counts.sum()), 3))
    R = np.array([b.T[:3, :3] for b in boxes], dtype=np.float64).reshape(-1, 3, 3)
    c = np.array([b.T[:3, 3] for b in boxes], dtype=np.float64).reshape(-1, 3)
    h = np.array([b.half_extents for b in boxes], dtype=np.float64).reshape(-1, 3)
    return _box_surface_points(u, counts, R, c, h)
