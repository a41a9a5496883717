"""Point-cloud scenes: loading, the distances every checker uses, and the compiled lookup.

A cloud scene is a set of points (metres, robot base frame) that stand for obstacle surfaces. A
camera samples surfaces with gaps between the points, so every point is treated as a small ball
of radius ``radius`` (the stated margin for those gaps): the distance of a query point x to the
cloud is ``min_p ‖x − p‖ − radius``. Every consumer uses that one definition — the compiled
planning checker (robot and tool spheres, :func:`elmp.geometry.compiled.cloud_min` through
:func:`elmp.geometry.compiled.scene_arrays`), the differentiable SDF of the optimizer, MPC and
policy metrics (:mod:`elmp.geometry.sdf`), and verification (:mod:`elmp.verification.verify`) — so
a path that one accepts the others accept.

The default radius is the cloud's median nearest-neighbour spacing (clipped to [2 mm, 5 cm]): a
body could otherwise graze a sampled surface "between" its points. A sparse cloud therefore gets
fat points and the planners keep their distance; pass ``point_radius`` to state it yourself. No
radius makes a cloud exact: a contact shallower than the gaps it leaves can go unseen, which is
why the measured rate of such misses is reported (reports/planning/cloud_scenes.py).

The compiled lookup bins the points into cubic cells and keeps, per cell, a lower bound on the
distance from anywhere in the cell to any point (a Euclidean distance transform of the occupied
cells, less √3 cells). A sphere in free space is accepted from that bound in O(1); near the cloud
the cells around it are searched shell by shell until no nearer point can remain, so the
distance it returns is exact (not an approximation of the grid) up to ``compiled.CLOUD_CAP``, beyond which it
returns a lower bound (enough for the planners, who only need to know how far they may move).
"""

from __future__ import annotations

import math
import os
import tokenize

import numpy as np

from elmp.errors import InputError

#: the most points a cloud scene may have (a 1280x720 depth image is 0.9 M)
MAX_CLOUD_POINTS = 2_000_000
RADIUS_RANGE = (0.002, 0.05)
CLOUD_SUFFIXES = (".npy", ".ply", ".pcd")


def as_cloud(points, where: str = "cloud", allow_empty: bool = True) -> np.ndarray:
    """Validate a point cloud: array-like (N, 3), finite -> float64 (N, 3)."""
    try:
        p = np.asarray(points, dtype=np.float64)
    except (TypeError, ValueError) as e:
        raise InputError(f"expected an (N, 3) array of numbers ({e})", where) from None
    if p.ndim != 2 or p.shape[1] != 3:
        raise InputError(f"expected an (N, 3) array of points, got shape {p.shape}", where)
    if not allow_empty and len(p) == 0:
        raise InputError("the point cloud is empty", where)
    if len(p) and not np.all(np.isfinite(p)):
        i = int(np.argmax(~np.all(np.isfinite(p), axis=1)))
        raise InputError(f"point {i} is not finite: {p[i].tolist()} ({int((~np.isfinite(p)).any(1).sum())} such; "
                         "drop a camera's invalid returns first)", f"{where}[{i}]")  # fmt: skip
    return p


def cloud_points(x, where: str = "point_cloud.points") -> np.ndarray:
    """A scene cloud: :func:`as_cloud`, non-empty, at most MAX_CLOUD_POINTS, in metres -> a
    read-only float64 copy."""
    a = np.array(as_cloud(x, where, allow_empty=False), dtype=np.float64)
    if len(a) > MAX_CLOUD_POINTS:
        raise InputError(f"{len(a)} points, more than the {MAX_CLOUD_POINTS} a scene may have "
                         "(downsample it, e.g. to a 5 mm voxel grid)", where)  # fmt: skip
    if np.abs(a).max() > 100.0:
        raise InputError("coordinates beyond 100 m: the cloud must be in metres, in the robot base frame", where)
    a.setflags(write=False)
    return a


MIN_VOXEL_M = 1e-4  # a finer voxel keeps every point of any real sensor, and overflows the voxel keys


def voxel_downsample(points, voxel: float, rng: np.random.Generator | None = None) -> np.ndarray:
    """One point per occupied voxel of edge ``voxel`` (m) — a random one with ``rng``, else the first.
    points (N, 3) -> (M, 3), M <= N; ``voxel`` <= 0 returns the points unchanged."""
    p = as_cloud(points)
    if not np.isfinite(voxel) or voxel < 0:
        raise InputError(f"must be 0 (keep every point) or a positive number of metres, got {voxel!r}", "voxel")
    if voxel == 0 or len(p) == 0:
        return p
    if voxel < MIN_VOXEL_M:
        raise InputError(f"must be at least {MIN_VOXEL_M:g} m (or 0: keep every point), got {voxel!r}", "voxel")
    if rng is not None:
        p = p[rng.permutation(len(p))]
    extent = float((p.max(0) - p.min(0)).max())
    if extent / voxel > 2.0**20:  # keys of three axes must fit one int64
        raise InputError(f"{voxel:g} m is too fine for a cloud {extent:.3g} m across (at most 2^20 voxels per axis)",
                         "voxel")  # fmt: skip
    keys = np.floor(p / voxel).astype(np.int64)
    keys -= keys.min(0)
    span = keys.max(0) + 1
    flat = (keys[:, 0] * span[1] + keys[:, 1]) * span[2] + keys[:, 2]  # one int64 per voxel (1-D unique)
    _, first = np.unique(flat, return_index=True)
    return p[np.sort(first)]


def depth_to_cloud(depth, fx: float, fy: float, cx: float, cy: float, T_world_camera=None,
                   max_depth: float = np.inf) -> np.ndarray:  # fmt: skip
    """A depth image -> its points in the world (robot base) frame.

    depth (H, W) metres along the optical axis (0, negative, non-finite or beyond ``max_depth``:
    no return); OpenCV pinhole intrinsics (pixel (u, v) at x = (u − cx) z / fx, y = (v − cy) z / fy,
    z forward, y down); ``T_world_camera`` (4, 4) the camera's pose in the base frame (default:
    identity) -> (N, 3) float64, one point per valid pixel, row-major."""
    d = np.asarray(depth, dtype=np.float64)
    if d.ndim != 2 or d.size == 0:
        raise InputError(f"expected an (H, W) depth image, got shape {d.shape}", "depth")
    for name, v in (("fx", fx), ("fy", fy)):
        if not (math.isfinite(float(v)) and float(v) > 0):
            raise InputError(f"must be a positive focal length in pixels, got {v!r}", name)
    for name, v in (("cx", cx), ("cy", cy)):
        if not math.isfinite(float(v)):
            raise InputError(f"must be a finite principal point in pixels, got {v!r}", name)
    T = np.eye(4) if T_world_camera is None else np.asarray(T_world_camera, dtype=np.float64)
    if T.shape != (4, 4) or not np.isfinite(T).all() or not np.allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-6):
        raise InputError("expected a finite rigid (4, 4) transform", "T_world_camera")
    return back_projected(d, fx, fy, cx, cy, T, max_depth)[0]


def back_projected(depth: np.ndarray, fx: float, fy: float, cx: float, cy: float, T: np.ndarray,
                   max_depth: float = np.inf) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """The one back-projection (OpenCV: the centre of pixel (u, v) is at integer (u, v); x = (u −
    cx) z / fx, y = (v − cy) z / fy): a checked (H, W) depth image and (4, 4) camera pose ->
    (world points (N, 3), their flat pixel indices v·W + u), valid pixels only, row-major."""
    flat = depth.reshape(-1)
    pix = np.flatnonzero(np.isfinite(flat) & (flat > 0) & (flat <= max_depth))
    z = flat[pix]
    v, u = np.divmod(pix, depth.shape[1])
    with np.errstate(over="ignore", invalid="ignore"):  # absurd intrinsics: non-finite points, refused by the caller
        cam = np.stack([(u - float(cx)) / float(fx) * z, (v - float(cy)) / float(fy) * z, z], axis=1)
        return cam @ T[:3, :3].T + T[:3, 3], pix


def load_cloud(path) -> np.ndarray:
    """A cloud file -> (N, 3) float64 points: ``.npy`` (N x 3), ``.ply`` (vertices, via trimesh),
    ``.pcd`` (fields x y z, via pypcd4). Errors name the file."""
    path = os.fspath(path)
    suffix = os.path.splitext(path)[1].lower()
    if suffix not in CLOUD_SUFFIXES:
        raise InputError(f"unknown point-cloud format {suffix or '(none)'!r}; known: {', '.join(CLOUD_SUFFIXES)}",
                         source=path)  # fmt: skip
    if not os.path.isfile(path):
        raise InputError("no such point-cloud file", source=path)
    _check_declared_size(path, suffix)
    try:
        if suffix == ".npy":
            pts = np.array(np.load(path, allow_pickle=False, mmap_mode="r"))  # the header's shape must fit the file
        elif suffix == ".ply":
            import trimesh

            geom = trimesh.load(path, process=False)
            pts = getattr(geom, "vertices", None)
            if pts is None:
                raise ValueError("no vertices")
        else:
            from pypcd4 import PointCloud as PCD

            pc = PCD.from_path(path)
            missing = [f for f in ("x", "y", "z") if f not in pc.fields]
            if missing:
                raise ValueError(f"no field(s) {', '.join(missing)} (fields: {', '.join(pc.fields)})")
            pts = pc.numpy(("x", "y", "z"))
    except InputError:
        raise
    except Exception as e:  # every reader's own error type: one line naming the file
        first = str(e).splitlines()[0] if str(e) else type(e).__name__
        raise InputError(f"not a readable {suffix} point cloud: {first}", source=path) from None
    pts = np.asarray(pts)
    if pts.dtype.kind not in "fiu":
        raise InputError(f"points of dtype {pts.dtype}, expected numbers", source=path)
    if suffix == ".pcd" and pts.ndim == 2:  # organised / invalid returns are NaN in PCD files
        pts = pts[np.isfinite(pts).all(1)]
    try:
        return cloud_points(pts, "points")
    except InputError as e:
        raise InputError(e.message, source=path) from None


def _header_lines(path: str, end: bytes, limit: int = 64 * 1024) -> tuple[list[bytes], int]:
    """The header lines of a PLY / PCD file up to and including the one starting with ``end``,
    and the byte offset of the data after it (ValueError without such a line in ``limit`` bytes)."""
    with open(path, "rb") as f:
        head = f.read(limit)
    lines, off = [], 0
    for raw in head.splitlines(keepends=True):
        off += len(raw)
        lines.append(raw.strip())
        if raw.strip().upper().startswith(end):
            return lines, off
    raise ValueError(f"no {end.decode()} line in the header")


def _check_declared_size(path: str, suffix: str) -> None:
    """Refuse a PLY / PCD file whose header declares more points than the file can hold (or than
    a scene may have) before a reader allocates for them: a 200-byte file claiming 10^9 points
    made pypcd4 allocate a gigabyte (found by the fuzz suite). A .npy is read memory-mapped, so
    numpy checks its header's shape against the file size itself."""
    if suffix == ".npy":
        shape = npy_shape(path)
        if len(shape) != 2 or shape[0] > MAX_CLOUD_POINTS:
            raise InputError(f"the header declares an array of shape {shape} (a scene cloud is N x 3, N <= "
                             f"{MAX_CLOUD_POINTS})", source=path)  # fmt: skip
        return
    size = os.path.getsize(path)
    try:
        if suffix == ".ply":
            lines, off = _header_lines(path, b"END_HEADER")
            fmt = next((ln.split()[1] for ln in lines if ln.lower().startswith(b"format ")), b"")
            if fmt.lower() not in (b"ascii", b"binary_little_endian", b"binary_big_endian"):
                raise ValueError(f"no valid format line (got {fmt[:40]!r})")
            counts = [int(ln.split()[2]) for ln in lines if ln.lower().startswith(b"element")]
            n = max(counts, default=0)
            per = 1 if fmt.lower().startswith(b"ascii") else 3  # at least a byte per ascii vertex, 3 per binary
        else:
            lines, off = _header_lines(path, b"DATA")
            kv = {ln.split()[0].upper(): ln.split()[1:] for ln in lines if ln.split()}
            n = int(kv.get(b"POINTS", [0])[0]) if b"POINTS" in kv else \
                int(kv.get(b"WIDTH", [0])[0]) * int(kv.get(b"HEIGHT", [1])[0])  # fmt: skip
            sizes = [int(x) for x in kv.get(b"SIZE", [])]
            counts = [int(x) for x in kv.get(b"COUNT", [])] or [1] * len(sizes)
            if any(c < 1 or c > 64 for c in counts) or any(z not in (1, 2, 4, 8) for z in sizes):
                raise ValueError(f"SIZE must be 1, 2, 4 or 8 and COUNT 1 to 64 per field, got {sizes} / {counts}")
            row = sum(a * b for a, b in zip(sizes, counts)) or 1
            data = lines[-1].split()
            mode = data[1].lower() if len(data) == 2 and data[0].upper() == b"DATA" else b""
            if mode not in (b"ascii", b"binary", b"binary_compressed"):
                raise ValueError(f"DATA must be ascii, binary or binary_compressed, not {lines[-1][:40]!r}")
            per = 1 if mode == b"ascii" else (row if mode == b"binary" else 0)
    except (ValueError, IndexError) as e:
        raise InputError(f"not a readable {suffix} point cloud: {e}", source=path) from None
    if n < 0 or n > MAX_CLOUD_POINTS:
        raise InputError(f"the header declares {n} points (a scene may have 1 to {MAX_CLOUD_POINTS})", source=path)
    if per and n * per > size - off:
        raise InputError(f"the header declares {n} points, more than the file's {size - off} data bytes can hold",
                         source=path)  # fmt: skip
    if suffix == ".pcd" and not per:  # binary_compressed: two uint32 sizes lead the data
        with open(path, "rb") as f:
            f.seek(off)
            sizes = np.frombuffer(f.read(8), dtype="<u4")
        if len(sizes) < 2 or int(sizes[0]) > size - off - 8 or int(sizes[1]) != n * row:
            raise InputError("the compressed data's sizes do not match its header", source=path)


#: a depth image larger than any camera's is refused before it is decoded
MAX_DEPTH_PIXELS = 4096 * 4096


def read_depth_image(path: str, depth_scale: float | None = None) -> np.ndarray:
    """A depth image file -> (H, W) float64 metres: ``.npy`` (metres unless ``depth_scale``) or a
    16-bit ``.png`` (millimetres unless ``depth_scale``, in metres per pixel unit). An image of
    more than :data:`MAX_DEPTH_PIXELS` is refused before it is decoded; an unreadable file, a
    foreign format or non-numeric pixels are one InputError naming the file, a bad scale one
    naming ``depth_scale``."""
    import os

    if not os.path.isfile(path):
        raise InputError("no such depth image", source=path)
    suffix = os.path.splitext(path)[1].lower()
    try:
        if suffix == ".npy":
            shape = npy_shape(path)
            if len(shape) != 2 or shape[0] * shape[1] > MAX_DEPTH_PIXELS:
                raise InputError(f"an array of shape {shape}; a depth image is H x W with at most "
                                 f"{MAX_DEPTH_PIXELS:,} pixels", source=path)  # fmt: skip
            depth = np.load(path, allow_pickle=False)
            scale = 1.0 if depth_scale is None else depth_scale
        elif suffix == ".png":
            from PIL import Image

            with Image.open(path) as im:
                w, h = im.size
                if w * h > MAX_DEPTH_PIXELS:
                    raise InputError(f"{w} x {h} pixels; a depth image may have at most {MAX_DEPTH_PIXELS:,}",
                                     source=path)  # fmt: skip
                depth = np.asarray(im)
            scale = 0.001 if depth_scale is None else depth_scale  # 16-bit millimetres
        else:
            raise InputError(f"unknown depth-image format {suffix or '(none)'!r}; known: .npy (metres), .png "
                             "(16-bit, millimetres)", source=path)  # fmt: skip
    except InputError:
        raise
    except Exception as e:  # the readers' own errors: one line naming the file
        raise InputError(f"not a readable {suffix} depth image: {str(e).splitlines()[0] if str(e) else e!r}",
                         source=path) from None  # fmt: skip
    if depth.dtype.kind not in "fiu":
        raise InputError(f"pixels of dtype {depth.dtype}, expected numbers", source=path)
    try:
        ok = not isinstance(scale, bool) and math.isfinite(float(scale)) and float(scale) > 0
    except (TypeError, ValueError):
        ok = False
    if not ok:
        raise InputError(f"must be a positive number of metres per unit, got {scale!r}", "depth_scale")
    return depth.astype(np.float64) * float(scale)


def npy_shape(path: str) -> tuple:
    """The shape a ``.npy`` file's header declares, read without loading (or mapping) the data
    (InputError naming the file when it is not a .npy file)."""
    try:
        with open(path, "rb") as f:
            version = np.lib.format.read_magic(f)
            if version == (1, 0):
                shape, _, dtype = np.lib.format.read_array_header_1_0(f)
            else:
                shape, _, dtype = np.lib.format.read_array_header_2_0(f)
    except (ValueError, OSError, SyntaxError, tokenize.TokenError) as e:  # (numpy tokenizes a header it cannot parse)
        why = str(e).splitlines()[0] if str(e) else repr(e)
        raise InputError(f"not a readable .npy file: {why}", source=path) from None
    if dtype.hasobject:
        raise InputError("not a readable .npy file: it holds Python objects (a pickle), not numbers", source=path)
    return tuple(int(x) for x in shape)


def default_radius(points: np.ndarray) -> float:
    """The median nearest-neighbour spacing (of at most 20,000 of the points), clipped to
    RADIUS_RANGE. Half of it left bodies free to graze sampled surfaces between their points: 7 of
    60 hybrid paths verified on 20,000-point clouds of fresh problems collided with the true
    primitives (reports/planning/README.md has the measurement at this default)."""
    from scipy.spatial import cKDTree

    if len(points) < 2:
        return RADIUS_RANGE[1]
    sub = points if len(points) <= 20_000 else points[np.random.default_rng(0).choice(len(points), 20_000, False)]
    d, _ = cKDTree(points).query(sub, k=2)
    spacing = float(np.median(d[:, 1]))
    return float(np.clip(spacing, *RADIUS_RANGE))


class PointCloud:
    """An obstacle cloud: ``points`` (N, 3) read-only, ``radius`` (m) of each point's ball, and the
    ``path`` it was read from (None when given inline). Equality compares the points."""

    __slots__ = ("points", "radius", "path", "radius_given", "_tree", "_grid")

    def __init__(self, points, radius: float | None = None, path: str | None = None):
        self.points = cloud_points(points)
        self.radius_given = radius is not None
        r = default_radius(self.points) if radius is None else float(radius)
        if not (math.isfinite(r) and 0.0 <= r <= 0.5):
            raise InputError(f"must be a number of metres in [0, 0.5], got {radius!r}", "point_cloud.point_radius")
        self.radius, self.path = r, path
        self._tree = self._grid = None

    def __eq__(self, other) -> bool:
        return isinstance(other, PointCloud) and self.radius == other.radius and \
            self.points.shape == other.points.shape and bool(np.array_equal(self.points, other.points))  # fmt: skip

    __hash__ = None

    def __len__(self) -> int:
        return len(self.points)

    def __repr__(self) -> str:
        return f"PointCloud({len(self.points)} points, radius {self.radius * 1000:.1f} mm)"

    @property
    def tree(self):
        """scipy ``cKDTree`` of the points (built on first use)."""
        if self._tree is None:
            from scipy.spatial import cKDTree

            self._tree = cKDTree(self.points)
        return self._tree

    @property
    def grid(self) -> tuple:
        """The compiled lookup's arrays (:func:`grid_arrays`, built on first use)."""
        if self._grid is None:
            from elmp.geometry.compiled import grid_arrays

            self._grid = grid_arrays(self.points, self.radius)
        return self._grid

    def distance(self, x) -> np.ndarray:
        """x (K, 3) -> (K,) exact ``min_p ‖x − p‖ − radius`` (KD-tree)."""
        d, _ = self.tree.query(np.asarray(x, dtype=np.float64).reshape(-1, 3))
        return d - self.radius

    def nearest(self, x) -> np.ndarray:
        """x (K, 3) -> (K,) index of each query's nearest point."""
        return self.tree.query(np.asarray(x, dtype=np.float64).reshape(-1, 3))[1]

    def sample(self, n: int, rng: np.random.Generator) -> np.ndarray:
        """n of the points (n, 3), uniformly without replacement (with it when the cloud is smaller)."""
        idx = rng.choice(len(self.points), n, replace=len(self.points) < n)
        return self.points[idx]

    def to_dict(self) -> dict:
        d = {"path": self.path} if self.path is not None else {"points": self.points.tolist()}
        if self.radius_given:
            d["point_radius"] = self.radius
        return d

    @staticmethod
    def from_dict(d, where: str = "scene.point_cloud", base_dir: str | None = None) -> PointCloud:
        """``{"path": FILE}`` (relative to ``base_dir``, the problem file's folder) or
        ``{"points": [[x, y, z], ...]}``, optionally ``"point_radius"`` (m)."""
        if not isinstance(d, dict):
            raise InputError("expected an object with 'path' or 'points'", where)
        unknown = sorted(set(d) - {"path", "points", "point_radius"})
        if unknown:
            raise InputError(f"unknown key(s) {', '.join(map(repr, unknown))}; known: path, points, point_radius",
                             where)  # fmt: skip
        if ("path" in d) == ("points" in d):
            raise InputError("give exactly one of 'path' and 'points'", where)
        radius = d.get("point_radius")
        if radius is not None and (isinstance(radius, bool) or not isinstance(radius, (int, float))):
            raise InputError(f"expected a number of metres, got {radius!r}", f"{where}.point_radius")
        if "points" in d:
            return PointCloud(cloud_points(d["points"], f"{where}.points"), radius)
        p = d["path"]
        if not isinstance(p, str) or not p:
            raise InputError(f"expected a file name, got {p!r}", f"{where}.path")
        full = p if os.path.isabs(p) or base_dir is None else os.path.join(base_dir, p)
        return PointCloud(_cached_load(os.path.abspath(full)), radius, os.path.abspath(full))


_CACHE: dict = {}


def _cached_load(path: str) -> np.ndarray:
    """load_cloud, once per (file, modification time, size) in this process: the problems of a
    set usually share one cloud file."""
    try:
        st = os.stat(path)
        key = (path, st.st_mtime_ns, st.st_size)
    except OSError:
        return load_cloud(path)
    if key not in _CACHE:
        if len(_CACHE) > 8:
            _CACHE.clear()
        _CACHE[key] = load_cloud(path)
    return _CACHE[key]
