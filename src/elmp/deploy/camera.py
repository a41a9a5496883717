"""A simulated depth camera: pybullet's TinyRenderer on a world with the scene, the robot and its tool.

The rendered world (:class:`SimWorld`) is the :class:`elmp.verification.bullet.BulletWorld` of the
evaluation code — the Panda URDF of ``pybullet_data`` (its visual meshes are what the camera sees),
the scene's primitives and the held tool's primitives at their exact poses — plus scripted moving
obstacles (:mod:`elmp.deploy.obstacles`). Renders are exact: back-projected points of a box lie on
it to float precision (TinyRenderer's half-pixel offset is compensated in the projection), of
spheres and cylinders within 0.1 mm (their meshes are tessellated finely). The robot is *in* the
picture, exactly as on a real robot; :mod:`elmp.deploy.self_filter` removes it again.

Conventions (stated once here):

- the camera frame is OpenCV's: x right, y down, z forward (the optical axis); ``T_world_camera``
  (4,4) maps camera coordinates to the world (robot base) frame;
- an image is indexed ``[row v, column u]``; OpenCV's pixel coordinates: the centre of pixel
  (u, v) is at integer (u, v) (it covers [u − ½, u + ½) × [v − ½, v + ½)), so a centred camera has
  ``cx = (W − 1) / 2``; the one back-projection is :func:`elmp.geometry.cloud.back_projected`;
- depth is the z coordinate in the camera frame (metres), *not* the ray length; an invalid pixel
  (no return, dropped, outside [near, far]) reads 0.

The sensor model (:func:`apply_sensor_model`) acts on a clean depth image in this order: edge
artefacts at depth discontinuities (flying pixels between foreground and background, or invalid
depth), Gaussian depth noise with a standard deviation ``noise_std + noise_quadratic · z²``, then
random pixel dropout. It is deterministic given the ``numpy.random.Generator``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from elmp.errors import InputError
from elmp.verification.bullet import BulletWorld

#: pixel labels of :attr:`DepthFrame.labels` (from pybullet's segmentation mask)
BACKGROUND, SCENE_LABEL, ROBOT_LABEL = 0, 1, 2


# --------------------------------------------------------------------------- configuration
@dataclass(frozen=True)
class Intrinsics:
    """Pinhole intrinsics in pixels: ``u = fx · x / z + cx``, ``v = fy · y / z + cy`` (OpenCV)."""

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float

    @staticmethod
    def from_fov(width: int, height: int, fov_deg: float) -> Intrinsics:
        """Square pixels, principal point at the image centre, ``fov_deg`` the *vertical* field of view."""
        f = 0.5 * height / math.tan(math.radians(fov_deg) / 2)
        return Intrinsics(int(width), int(height), f, f, (width - 1) / 2, (height - 1) / 2)

    @property
    def K(self) -> np.ndarray:
        """(3,3) camera matrix."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])


@dataclass(frozen=True)
class CameraConfig:
    """One depth camera: image size, field of view, pose (a look-at), range and sensor artefacts.

    Units: pixels, degrees (``fov_deg``, vertical), metres; probabilities in [0, 1].

    - ``noise_std`` (m) and ``noise_quadratic`` (1/m): Gaussian depth noise of standard deviation
      ``noise_std + noise_quadratic · z²`` on every valid pixel (structured light / ToF-like growth);
    - ``dropout``: each valid pixel independently reads invalid with this probability;
    - ``edge_threshold`` (m): a pixel lies on a depth discontinuity when the depth of a 4-neighbour
      differs by more than this, or a 4-neighbour has no return;
    - ``edge_flying``: an edge pixel becomes a *flying pixel* with this probability — a depth drawn
      uniformly between the nearest and farthest valid depth of its 4-neighbourhood (a mixed
      foreground/background return);
    - ``edge_invalid``: an edge pixel reads invalid with this probability (checked first).
    """

    width: int = 160
    height: int = 120
    fov_deg: float = 70.0
    eye: tuple[float, float, float] = (-0.2, 0.9, 1.2)
    target: tuple[float, float, float] = (0.6, 0.0, 0.3)
    up: tuple[float, float, float] = (0.0, 0.0, 1.0)
    near: float = 0.1
    far: float = 3.0
    noise_std: float = 0.0
    noise_quadratic: float = 0.0
    dropout: float = 0.0
    edge_threshold: float = 0.05
    edge_flying: float = 0.0
    edge_invalid: float = 0.0
    name: str = "camera"

    def __post_init__(self):
        self.validate()

    def validate(self, where: str = "camera") -> None:
        """Raise :class:`InputError` naming the first bad field."""
        for k in ("width", "height"):
            v = getattr(self, k)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 2:
                raise InputError(f"expected an integer >= 2, got {v!r}", f"{where}.{k}")
        for k in ("eye", "target", "up"):
            v = np.asarray(getattr(self, k), dtype=np.float64)
            if v.shape != (3,) or not np.all(np.isfinite(v)):
                raise InputError(f"expected 3 finite numbers, got {getattr(self, k)!r}", f"{where}.{k}")
        numbers = ("fov_deg", "near", "far", "noise_std", "noise_quadratic", "dropout", "edge_threshold",
                   "edge_flying", "edge_invalid")  # fmt: skip
        finite = {}
        for k in numbers:
            v = getattr(self, k)
            if isinstance(v, bool) or not isinstance(v, (int, float, np.floating, np.integer)):
                raise InputError(f"expected a number, got {v!r}", f"{where}.{k}")
            finite[k] = float(v)
        for k, v in finite.items():
            if not math.isfinite(v):
                raise InputError(f"must be finite, got {v}", f"{where}.{k}")
        if not 0.0 < finite["fov_deg"] < 180.0:
            raise InputError(f"must lie in (0, 180) degrees, got {self.fov_deg}", f"{where}.fov_deg")
        if finite["near"] <= 0:
            raise InputError(f"must be positive, got {self.near}", f"{where}.near")
        if finite["far"] <= finite["near"]:
            raise InputError(f"must exceed near ({self.near}), got {self.far}", f"{where}.far")
        for k in ("noise_std", "noise_quadratic", "edge_threshold"):
            if finite[k] < 0:
                raise InputError(f"must be non-negative, got {finite[k]}", f"{where}.{k}")
        for k in ("dropout", "edge_flying", "edge_invalid"):
            if not 0.0 <= finite[k] <= 1.0:
                raise InputError(f"a probability must lie in [0, 1], got {finite[k]}", f"{where}.{k}")
        fwd = np.asarray(self.target, dtype=np.float64) - np.asarray(self.eye, dtype=np.float64)
        if np.linalg.norm(fwd) < 1e-9:
            raise InputError("eye and target coincide", f"{where}.target")
        if np.linalg.norm(np.cross(fwd, np.asarray(self.up, dtype=np.float64))) < 1e-9 * np.linalg.norm(fwd):
            raise InputError("up is parallel to the viewing direction (or zero)", f"{where}.up")

    @property
    def intrinsics(self) -> Intrinsics:
        return Intrinsics.from_fov(self.width, self.height, self.fov_deg)

    @property
    def T_world_camera(self) -> np.ndarray:
        return look_at(self.eye, self.target, self.up)

    def clean(self) -> CameraConfig:
        """The same camera without any sensor artefact (ground-truth renders)."""
        return replace(self, noise_std=0.0, noise_quadratic=0.0, dropout=0.0, edge_flying=0.0, edge_invalid=0.0)

    def to_dict(self) -> dict:
        from dataclasses import asdict

        return asdict(self)

    @staticmethod
    def from_dict(d, where: str = "camera") -> CameraConfig:
        from elmp.errors import require_mapping

        d = require_mapping(d, where)
        known = set(CameraConfig.__dataclass_fields__)
        unknown = sorted(set(d) - known)
        if unknown:
            raise InputError(f"unknown field(s) {unknown}; known: {sorted(known)}", where)
        kw = {k: (tuple(v) if isinstance(v, list) else v) for k, v in d.items()}
        return CameraConfig(**kw)


def default_cameras(**overrides) -> tuple[CameraConfig, ...]:
    """Two cameras over the robot's shoulders looking at the workspace in front of it (x ≈ 0.3–1.3 m),
    so that the insides of shelves and drawers that face the robot are seen. ``overrides`` (e.g.
    ``noise_std=0.002``) apply to both."""
    left = CameraConfig(eye=(-0.25, 0.9, 1.25), target=(0.6, 0.0, 0.3), name="left", **overrides)
    right = CameraConfig(eye=(-0.25, -0.9, 1.25), target=(0.6, 0.0, 0.3), name="right", **overrides)
    return left, right


def look_at(eye, target, up=(0.0, 0.0, 1.0)) -> np.ndarray:
    """T_world_camera (4,4), OpenCV axes: z from ``eye`` towards ``target``, y down (against ``up``)."""
    eye = np.asarray(eye, dtype=np.float64)
    z = np.asarray(target, dtype=np.float64) - eye
    z /= np.linalg.norm(z)
    x = np.cross(z, np.asarray(up, dtype=np.float64))
    n = np.linalg.norm(x)
    if n < 1e-9:
        raise InputError("up is parallel to the viewing direction", "camera.up")
    x /= n
    y = np.cross(z, x)
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = x, y, z, eye
    return T


# --------------------------------------------------------------------------- back-projection
def back_project(depth, intrinsics: Intrinsics, T_world_camera, return_pixels: bool = False):
    """World points of the valid pixels of a depth image.

    Parameters
    ----------
    depth : array (H, W), metres (z in the camera frame); 0, negative or non-finite = invalid
    intrinsics : Intrinsics of the image (``width == W``, ``height == H``)
    T_world_camera : (4, 4) OpenCV camera pose
    return_pixels : also return the flat pixel indices ``v * W + u`` of the points

    Returns
    -------
    points : (N, 3) float64 world coordinates, N = number of valid pixels (row-major order)
    pixels : (N,) int64, only with ``return_pixels``
    """
    depth = np.asarray(depth, dtype=np.float64)
    if depth.shape != (intrinsics.height, intrinsics.width):
        raise InputError(
            f"expected a ({intrinsics.height}, {intrinsics.width}) image for these intrinsics, got {depth.shape}",
            "depth",
        )
    T = np.asarray(T_world_camera, dtype=np.float64)
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        raise InputError("expected a finite (4, 4) transform", "T_world_camera")
    from elmp.geometry.cloud import back_projected

    pts, pix = back_projected(depth, intrinsics.fx, intrinsics.fy, intrinsics.cx, intrinsics.cy, T)
    return (pts, pix) if return_pixels else pts


# --------------------------------------------------------------------------- sensor model
def _neighbours(d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The 4-neighbours' depths (4, H, W) of an image (H, W) and whether each has a return; image
    borders replicate the border pixel (no false edges there)."""
    P = np.pad(d, 1, mode="edge")
    Pv = np.pad(d > 0, 1, mode="edge")
    shifts = [(slice(0, -2), slice(1, -1)), (slice(2, None), slice(1, -1)),
              (slice(1, -1), slice(0, -2)), (slice(1, -1), slice(2, None))]  # fmt: skip
    return np.stack([P[s] for s in shifts]), np.stack([Pv[s] for s in shifts])


def depth_edges(depth: np.ndarray, threshold: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Depth discontinuities of a clean image (H, W) (0 = no return).

    Returns ``edge`` (H, W) bool — a valid pixel whose 4-neighbour differs by more than
    ``threshold`` m or has no return (image borders do not count) — and the nearest / farthest valid
    depth over each pixel's 4-neighbourhood (itself included), (H, W) each."""
    d = np.asarray(depth, dtype=np.float64)
    valid = d > 0
    nb, nbv = _neighbours(d)
    jump = nbv & (np.abs(nb - d) > threshold)
    edge = valid & (jump.any(0) | (~nbv).any(0))
    lo = np.where(nbv, nb, np.inf).min(0)
    hi = np.where(nbv, nb, -np.inf).max(0)
    lo = np.where(valid, np.minimum(lo, d), lo)
    hi = np.where(valid, np.maximum(hi, d), hi)
    return edge, lo, hi


def edge_filter(depth, threshold: float) -> np.ndarray:
    """The depth image (H, W) with every pixel whose depth differs from a valid 4-neighbour's by more
    than ``threshold`` m set invalid (0): what real depth pipelines do against flying pixels, at the
    cost of the outermost pixels of each silhouette. Pixels next to *no* return are kept."""
    d = np.array(depth, copy=True)
    nb, nbv = _neighbours(d.astype(np.float64))
    jump = (d > 0) & (nbv & (np.abs(nb - d) > threshold)).any(0)
    d[jump] = 0
    return d


def apply_sensor_model(depth, cfg: CameraConfig, rng: np.random.Generator) -> np.ndarray:
    """Clean depth (H, W) (metres, 0 = no return) -> what the sensor reports (H, W) float32.

    Edge artefacts, then Gaussian noise, then dropout (see :class:`CameraConfig`); readings pushed
    outside [near, far] by the noise become invalid (0). Deterministic given ``rng``."""
    d = np.asarray(depth, dtype=np.float64).copy()
    H, W = d.shape
    if cfg.edge_flying > 0 or cfg.edge_invalid > 0:
        edge, lo, hi = depth_edges(d, cfg.edge_threshold)
        r = rng.random((H, W))
        invalid = edge & (r < cfg.edge_invalid)
        flying = edge & ~invalid & (r < cfg.edge_invalid + cfg.edge_flying * (1 - cfg.edge_invalid))
        mix = rng.random((H, W))
        d[flying] = lo[flying] + mix[flying] * (hi[flying] - lo[flying])
        d[invalid] = 0.0
    valid = d > 0
    if cfg.noise_std > 0 or cfg.noise_quadratic > 0:
        sigma = cfg.noise_std + cfg.noise_quadratic * d * d
        d = np.where(valid, d + sigma * rng.standard_normal((H, W)), 0.0)
        d[valid & ((d < cfg.near) | (d > cfg.far))] = 0.0
    if cfg.dropout > 0:
        d[rng.random((H, W)) < cfg.dropout] = 0.0
    return d.astype(np.float32)


# --------------------------------------------------------------------------- rendering
@dataclass
class DepthFrame:
    """One camera frame.

    ``depth`` (H, W) float32 m, 0 = invalid (what the sensor reports); ``clean`` (H, W) float32 the
    artefact-free depth; ``labels`` (H, W) int8 ground truth per pixel of the *clean* render
    (BACKGROUND, SCENE_LABEL, ROBOT_LABEL — robot or held tool); ``time`` s of simulated time."""

    depth: np.ndarray
    clean: np.ndarray
    labels: np.ndarray
    intrinsics: Intrinsics
    T_world_camera: np.ndarray
    camera: str = "camera"
    time: float = 0.0
    render_s: float = 0.0

    def points(self, clean: bool = False, return_pixels: bool = False):
        """Back-projected world points (N, 3) of the valid pixels (see :func:`back_project`)."""
        return back_project(self.clean if clean else self.depth, self.intrinsics, self.T_world_camera, return_pixels)


class SimWorld(BulletWorld):
    """The world the camera sees: :class:`BulletWorld`'s robot (the URDF's visual meshes), the scene's
    and the held tool's primitives, posed at a configuration, plus scripted moving obstacles posed at
    a time. Primitives are visual-only bodies with exact boxes and finely tessellated spheres and
    cylinders; no collision queries are run here (self pairs are not built). Use :meth:`set_state`,
    then :meth:`render`."""

    #: tessellation of the visual meshes of curved primitives (pybullet's own sphere is coarse: its
    #: rendered surface lies up to 6.6 % of the radius inside the true one; these stay within 0.1 %)
    SPHERE_SUBDIVISIONS = 4
    CYLINDER_SECTIONS = 96

    def __init__(self, robot=None):
        super().__init__(robot, self_pairs=[], tool_links=[])
        self.moving: tuple = ()
        self.moving_bodies: list[int] = []
        self.time = 0.0
        self._visuals: dict = {}

    def _visual(self, prim) -> int:
        """A visual shape of the primitive's geometry (cached per geometry): boxes exactly, spheres and
        cylinders as finely tessellated meshes."""
        pb, cid = self.pb, self.cid
        if prim.type == "box":
            key = ("box", tuple(prim.half_extents))
        elif prim.type == "cylinder":
            key = ("cylinder", prim.radius, prim.height)
        else:
            key = ("sphere", prim.radius)
        if key not in self._visuals:
            if prim.type == "box":
                vid = pb.createVisualShape(pb.GEOM_BOX, halfExtents=list(prim.half_extents), physicsClientId=cid)
            else:
                import trimesh

                if prim.type == "cylinder":
                    n = self.CYLINDER_SECTIONS
                    m = trimesh.creation.cylinder(radius=prim.radius, height=prim.height, sections=n)
                else:
                    m = trimesh.creation.icosphere(subdivisions=self.SPHERE_SUBDIVISIONS, radius=prim.radius)
                # vertices on the true surface are inside it between them: push the mesh out so that
                # its faces straddle the surface (half the chord sagitta outside, half inside)
                sag = 0.5 * self._sagitta(prim)
                v = m.vertices + sag * m.vertex_normals
                faces = m.faces.reshape(-1).astype(int).tolist()
                vid = pb.createVisualShape(pb.GEOM_MESH, vertices=v.tolist(), indices=faces, physicsClientId=cid)
            self._visuals[key] = vid
        return self._visuals[key]

    def _sagitta(self, prim) -> float:
        if prim.type == "cylinder":
            return prim.radius * (1 - math.cos(math.pi / self.CYLINDER_SECTIONS))
        # icosphere: the largest edge subtends about 1.1 rad / 2^subdivisions
        return prim.radius * (1 - math.cos(0.55 / 2**self.SPHERE_SUBDIVISIONS))

    def _body(self, prim, T=None) -> int:
        """A visual-only body (the camera needs no collision shapes) at prim's pose (or ``T``)."""
        from elmp.geometry.transforms import matrix_to_pose_np

        p, (w, x, y, z) = matrix_to_pose_np(prim.T if T is None else T)
        return self.pb.createMultiBody(0, -1, self._visual(prim), basePosition=p.tolist(),
                                       baseOrientation=[x, y, z, w], physicsClientId=self.cid)  # fmt: skip

    def set_problem(self, scene, tool=None, moving=()) -> None:
        """Replace the static obstacles, the held tool and the moving obstacles
        (:class:`elmp.deploy.obstacles.MovingObstacle`, posed at t = 0 until :meth:`set_state`)."""
        super().set_problem(scene, tool)
        for b in self.moving_bodies:
            self.pb.removeBody(b, physicsClientId=self.cid)
        self.moving = tuple(moving)
        self.moving_bodies = [self._body(m.primitive_at(0.0)) for m in self.moving]

    def set_state(self, q, t: float = 0.0) -> None:
        """Pose the robot at q (dof,) rad (fingers at their held values), the tool at FK(q)'s TCP and
        the moving obstacles at time t (s)."""
        pb, cid = self.pb, self.cid
        q = np.asarray(q, dtype=np.float64).reshape(-1)
        if q.shape != (self.robot.dof,) or not np.all(np.isfinite(q)):
            raise InputError(f"expected {self.robot.dof} finite joint values, got {q.tolist()}", "q")
        self.set_configuration(q)
        for b, m in zip(self.moving_bodies, self.moving):
            c = m.position(t)
            w, x, y, z = m.primitive.quaternion
            pb.resetBasePositionAndOrientation(b, c.tolist(), [x, y, z, w], physicsClientId=cid)
        self.time = float(t)

    @property
    def robot_bodies(self) -> list[int]:
        return [self.body] + list(self.tool_bodies)

    def render(self, cfg: CameraConfig, rng: np.random.Generator | None = None) -> DepthFrame:
        """Render ``cfg`` on the current state (TinyRenderer, no GUI) and apply its sensor model."""
        import time

        t0 = time.perf_counter()
        clean, seg = render_depth(self.pb, self.cid, cfg)
        labels = np.full(seg.shape, BACKGROUND, dtype=np.int8)
        labels[seg >= 0] = SCENE_LABEL
        labels[np.isin(seg, self.robot_bodies)] = ROBOT_LABEL
        clean[labels == BACKGROUND] = 0.0
        rng = rng if rng is not None else np.random.default_rng(0)
        depth = apply_sensor_model(clean, cfg, rng)
        return DepthFrame(depth, clean, labels, cfg.intrinsics, cfg.T_world_camera, cfg.name, self.time,
                          time.perf_counter() - t0)  # fmt: skip


def gl_view_projection(cfg: CameraConfig) -> tuple[list[float], list[float]]:
    """pybullet's column-major (16,) view and projection matrices of an OpenCV camera."""
    import pybullet as pb

    T_world_gl = cfg.T_world_camera @ np.diag([1.0, -1.0, -1.0, 1.0])  # OpenGL: y up, looking along -z
    T_gl_world = np.linalg.inv(T_world_gl)
    view = T_gl_world.T.reshape(-1).tolist()  # column-major
    proj = list(pb.computeProjectionMatrixFOV(cfg.fov_deg, cfg.width / cfg.height, cfg.near, cfg.far))
    # TinyRenderer samples each pixel at its corner, not its centre: shift the image plane by half
    # a pixel (1/W, 1/H in normalised device coordinates) so that pixel (u, v) shows the ray through
    # its centre, integer (u, v) of ``cfg.intrinsics`` (back-projection is then exact to float precision)
    proj[8] += 1.0 / cfg.width
    proj[9] += 1.0 / cfg.height
    return view, proj


def render_depth(pb, cid: int, cfg: CameraConfig) -> tuple[np.ndarray, np.ndarray]:
    """-> clean depth (H, W) float32 metres (0 where nothing is hit within [near, far]) and pybullet's
    segmentation mask (H, W) int (body unique id, -1 background) of client ``cid``."""
    view, proj = gl_view_projection(cfg)
    _, _, _, zbuf, seg = pb.getCameraImage(
        cfg.width, cfg.height, view, proj, renderer=pb.ER_TINY_RENDERER, physicsClientId=cid
    )
    zbuf = np.asarray(zbuf, dtype=np.float64).reshape(cfg.height, cfg.width)
    seg = np.asarray(seg, dtype=np.int64).reshape(cfg.height, cfg.width)
    n, f = cfg.near, cfg.far
    z = f * n / (f - (f - n) * zbuf)  # OpenGL depth buffer -> metric z
    z[(zbuf >= 1.0 - 1e-7) | (seg < 0)] = 0.0
    return z.astype(np.float32), seg


@dataclass
class Capture:
    """Frames of every camera at one instant, their merged world cloud and its labels."""

    frames: list[DepthFrame]
    points: np.ndarray  # (N, 3) world, every camera's valid pixels
    labels: np.ndarray  # (N,) int8 ground-truth label of each point's pixel (of the clean render)
    time: float = 0.0
    render_s: float = 0.0
    extras: dict = field(default_factory=dict)


def capture(world: SimWorld, cameras, rng: np.random.Generator | None = None,
            edge_threshold: float | None = None) -> Capture:  # fmt: skip
    """Render every camera on ``world``'s current state and merge their back-projected clouds.

    With ``edge_threshold`` (m) the measured images are first cleaned by :func:`edge_filter`."""
    rng = rng if rng is not None else np.random.default_rng(0)
    frames = [world.render(c, rng) for c in cameras]
    pts, lab = [], []
    for fr in frames:
        if edge_threshold is not None:
            fr.depth = edge_filter(fr.depth, edge_threshold)
        p, pix = fr.points(return_pixels=True)
        pts.append(p)
        lab.append(fr.labels.reshape(-1)[pix])
    return Capture(
        frames,
        np.concatenate(pts) if pts else np.zeros((0, 3)),
        np.concatenate(lab) if lab else np.zeros(0, dtype=np.int8),
        world.time,
        sum(f.render_s for f in frames),
    )
