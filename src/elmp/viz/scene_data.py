"""Problems and trajectories turned into plain data for the viewers (no rendering here).

Both viewers (:mod:`elmp.viz.html`, a static page, and :mod:`elmp.viz.viewer`, a live viser
server) draw the same things, computed once here with elmp's own forward kinematics:

- :class:`RobotVisual`: the robot's link meshes (its collision meshes, vertex-clustered below
  ``max_triangles`` in total when a robot brings bigger ones), in the link frames; the gripper
  ghost (hand and fingers in the TCP frame) drawn at the target; optionally the fitted collision
  spheres in their link frames;
- :class:`ViewData`, one per shown trajectory: the per-waypoint poses ``T_world_frame`` of the
  shown frames (mesh links, then the TCP), the scene primitives (world frame), the tool
  primitives (TCP frame), the target TCP pose, the tool's spheres (TCP frame) and a bounding
  sphere for the camera.

Shapes are unit primitives times a scale so that any renderer can draw them from three cached
geometries: a box ``[-1, 1]^3`` scaled by its half extents, a cylinder of radius 1 along z over
``[-1, 1]`` scaled by ``(r, r, height / 2)``, a unit sphere scaled by ``r``.

Trajectory files (``docs/formats.md``, format ``elmp.trajectory/1``) are read by
:func:`load_trajectories`; bad input raises :class:`elmp.errors.InputError` naming the field.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from elmp.errors import InputError, as_positive
from elmp.geometry.primitives import Box, Cylinder, Sphere
from elmp.geometry.transforms import invert_transform_np, matrix_to_quat_np
from elmp.protocol import DT
from elmp.robot.description import RobotDescription, default_robot
from elmp.types import TRAJECTORY_FORMAT, Problem, Trajectory, as_configurations

#: the whole robot's link meshes are kept below this many triangles (the Panda's have 3,472)
MAX_TRIANGLES = 6000


# ----------------------------------------------------------------------------- shapes and meshes


@dataclass(frozen=True)
class MeshData:
    vertices: np.ndarray  # (V,3) float32, link frame
    faces: np.ndarray  # (F,3) int32

    @property
    def n_triangles(self) -> int:
        return len(self.faces)


@dataclass(frozen=True)
class Shape:
    """A primitive as plain data: ``matrix`` (4,4) is its pose in the parent frame (world or TCP),
    ``scale`` maps the unit primitive of its type onto it (see the module docstring)."""

    type: str  # "box" | "cylinder" | "sphere"
    name: str
    matrix: np.ndarray
    scale: tuple[float, float, float]

    @property
    def position(self) -> np.ndarray:
        return self.matrix[:3, 3].copy()

    @property
    def quaternion(self) -> np.ndarray:
        """(w, x, y, z)."""
        return matrix_to_quat_np(self.matrix[:3, :3])

    @property
    def scaled_matrix(self) -> np.ndarray:
        """pose @ diag(scale): the unit primitive to the parent frame."""
        return self.matrix @ np.diag([*self.scale, 1.0])


def shape_of(prim) -> Shape | None:
    """A scene or tool primitive as a :class:`Shape`; None for padding primitives (zero size)."""
    if prim.is_padding:
        return None
    T = np.array(prim.T, dtype=np.float64)
    if isinstance(prim, Box):
        s = tuple(float(h) for h in prim.half_extents)
    elif isinstance(prim, Cylinder):
        s = (float(prim.radius), float(prim.radius), float(prim.height) / 2)
    elif isinstance(prim, Sphere):
        s = (float(prim.radius),) * 3
    else:  # pragma: no cover - the primitive vocabulary is closed
        raise TypeError(f"unknown primitive {type(prim).__name__}")
    return Shape(prim.type, getattr(prim, "name", "") or "", T, s)


def decimate(vertices: np.ndarray, faces: np.ndarray, max_faces: int) -> tuple[np.ndarray, np.ndarray]:
    """Vertex-clustering decimation: snap vertices to a grid, merge each cell's vertices into their
    mean, drop collapsed and duplicate triangles; the cell grows until at most ``max_faces`` remain.
    Meshes already small enough are returned unchanged."""
    vertices = np.asarray(vertices, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    if len(faces) <= max_faces:
        return vertices, faces
    extent = float(np.ptp(vertices, axis=0).max()) or 1.0
    cell = extent / 200.0
    for _ in range(60):
        key = np.floor((vertices - vertices.min(0)) / cell).astype(np.int64)
        _, inverse = np.unique(key, axis=0, return_inverse=True)
        inverse = inverse.reshape(-1)
        n = inverse.max() + 1
        merged = np.zeros((n, 3))
        np.add.at(merged, inverse, vertices)
        merged /= np.bincount(inverse, minlength=n)[:, None]
        f = inverse[faces]
        f = f[(f[:, 0] != f[:, 1]) & (f[:, 1] != f[:, 2]) & (f[:, 0] != f[:, 2])]
        f = f[np.unique(np.sort(f, axis=1), axis=0, return_index=True)[1]] if len(f) else f
        if len(f) <= max_faces:
            used = np.unique(f)
            remap = np.full(n, -1, dtype=np.int64)
            remap[used] = np.arange(len(used))
            return merged[used], remap[f]
        cell *= 1.25
    raise ValueError(f"cannot decimate a mesh of {len(faces)} triangles below {max_faces}")  # pragma: no cover


@dataclass(frozen=True, eq=False)
class RobotVisual:
    """What the viewers draw of the robot itself, the same for every problem.

    ``frame_names[k]`` is the k-th shown frame (mesh links in frame order, then the TCP, last);
    ``robot_index[k]`` its index in ``robot.frame_names``; ``meshes[k]`` its mesh (None for the
    TCP); ``ghost``: (shown frame index, T_tcp_link) of the links drawn at the target;
    ``sphere_frame`` (M,) shown frame of each collision sphere, ``spheres`` (M,4) [x, y, z, r]
    in that frame (empty unless built with ``spheres=True``)."""

    robot: RobotDescription
    frame_names: tuple[str, ...]
    robot_index: tuple[int, ...]
    meshes: tuple[MeshData | None, ...]
    ghost: tuple[tuple[int, np.ndarray], ...]
    sphere_frame: np.ndarray
    spheres: np.ndarray

    @property
    def tcp_slot(self) -> int:
        return len(self.frame_names) - 1

    @property
    def n_triangles(self) -> int:
        return sum(m.n_triangles for m in self.meshes if m is not None)


_VISUALS: dict = {}


def robot_visual(
    robot: RobotDescription | None = None, spheres: bool = False, max_triangles: int = MAX_TRIANGLES
) -> RobotVisual:
    """The robot's meshes (collision meshes, decimated to ``max_triangles`` in total if needed),
    the target ghost and, with ``spheres``, its collision spheres. Cached per robot."""
    robot = robot or default_robot()
    key = (id(robot), bool(spheres), int(max_triangles))
    if key in _VISUALS and _VISUALS[key].robot is robot:
        return _VISUALS[key]
    from elmp.robot.kinematics import Kinematics
    from elmp.robot.spheres import load_link_mesh

    links = list(robot.collision_links)
    raw = [load_link_mesh(robot, link) for link in links]
    total = sum(len(m.faces) for m in raw)
    meshes = []
    for m in raw:
        budget = len(m.faces) if total <= max_triangles else max(12, int(max_triangles * len(m.faces) / total))
        v, f = decimate(m.vertices, m.faces, budget)
        meshes.append(MeshData(np.ascontiguousarray(v, np.float32), np.ascontiguousarray(f, np.int32)))

    sphere_frame = np.zeros(0, dtype=np.int64)
    sphere_arr = np.zeros((0, 4))
    if spheres:
        from elmp.robot.spheres import sphere_model

        sm = sphere_model(robot)
        for fi in np.unique(sm.frame):  # spheres on a frame without a mesh: show that frame too
            if robot.frame_names[fi] not in links:
                links.append(robot.frame_names[fi])
                meshes.append(None)
        slot = {name: k for k, name in enumerate(links)}
        sphere_frame = np.array([slot[robot.frame_names[fi]] for fi in sm.frame], dtype=np.int64)
        sphere_arr = np.concatenate([sm.centres, sm.radii[:, None]], axis=1).astype(np.float64)

    names = tuple(links) + (robot.tcp,)
    index = tuple(robot.frame_index(n) for n in names)
    # the ghost: hand and fingers relative to the TCP (a fixed transform, any q gives it)
    import torch

    with torch.no_grad():
        q0 = torch.as_tensor(robot.neutral[None], dtype=torch.float64)
        T0 = Kinematics(robot, torch.float64).forward(q0)[0].numpy()
    T_tcp_world = invert_transform_np(T0[robot.frame_index(robot.tcp)])
    ghost = tuple((k, T_tcp_world @ T0[index[k]]) for k, n in enumerate(names) if n in robot.gripper_links)
    vis = RobotVisual(robot, names, index, tuple(meshes) + (None,), ghost, sphere_frame, sphere_arr)
    _VISUALS[key] = vis
    return vis


# ----------------------------------------------------------------------------- per trajectory


@dataclass(frozen=True, eq=False)
class ViewData:
    """One trajectory (or one problem at its start) as plain data; see the module docstring."""

    label: str
    problem_id: str | None
    env: str
    planner: str
    dt: float
    configurations: np.ndarray  # (T, dof)
    frames: np.ndarray  # (T, K, 4, 4) T_world_frame of RobotVisual.frame_names
    obstacles: tuple[Shape, ...]  # world frame
    tool: tuple[Shape, ...]  # TCP frame
    tool_name: str
    target: np.ndarray | None  # (4,4) T_world_tcp
    tool_spheres: np.ndarray  # (S,4) TCP frame; empty without spheres or tool
    centre: np.ndarray  # (3,) of a sphere around everything shown
    radius: float
    verdict: dict | None = None  # the trajectory's verified outcome: status, success, collision, errors
    cloud: np.ndarray | None = None  # (P,3) world frame: the scene's point cloud (at most MAX_SHOWN_POINTS)
    #: (T,) s: when each waypoint is reached — the trajectory's ``time_from_start`` (its timing), else
    #: ``dt`` apart
    times: np.ndarray | None = None

    @property
    def n_frames(self) -> int:
        return len(self.configurations)

    @property
    def clock(self) -> np.ndarray:
        """(T,) s: the time of each waypoint (``times``, else every ``dt``)."""
        return self.times if self.times is not None else self.dt * np.arange(self.n_frames, dtype=np.float64)


_CUBE = np.array([[x, y, z, 1.0] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)])


def _corners(s: Shape, T_parent: np.ndarray | None = None) -> np.ndarray:
    """(8,3) corners of the box around a shape (its unit cube, scaled and posed)."""
    M = s.scaled_matrix if T_parent is None else T_parent @ s.scaled_matrix
    return (_CUBE @ M.T)[:, :3]


#: a scene cloud is shown through a uniform sample of at most this many points
MAX_SHOWN_POINTS = 30_000


def _bounds(frames: np.ndarray, obstacles, tool: tuple[Shape, ...], target, cloud=None) -> tuple[np.ndarray, float]:
    """Centre and radius of the axis-aligned box around the robot along the path (padded by
    10 cm), the scene (its cloud's 1st-99th percentile box: stray far returns do not shrink the
    view), and the target with its tool."""
    pts = [frames[:, :, :3, 3].reshape(-1, 3) + d for d in (-0.1, 0.1)]
    pts += [_corners(s) for s in obstacles]
    if cloud is not None and len(cloud):
        pts += [np.percentile(cloud, [1, 99], axis=0)]
    if target is not None:
        pts += [target[:3, 3][None] + d for d in (-0.1, 0.1)]
        pts += [_corners(s, target) for s in tool]
    pts = np.concatenate(pts)
    lo, hi = pts.min(0), pts.max(0)
    return (lo + hi) / 2, max(float(np.linalg.norm(hi - lo)) / 2, 0.3)


def view_data(
    problem: Problem | None,
    configurations=None,
    *,
    visual: RobotVisual | None = None,
    dt: float = DT,
    planner: str = "",
    label: str | None = None,
    spheres: bool = False,
    where: str = "configurations",
    verdict: dict | None = None,
    times=None,
) -> ViewData:
    """One problem (None: the robot alone) with a path ``configurations`` (T, dof); without a
    path, the problem's start configuration (one waypoint). ``times`` (T,): the path's
    ``time_from_start`` (the clock of the playback; None: every ``dt``)."""
    import torch

    from elmp.robot.kinematics import Kinematics

    visual = visual or robot_visual(spheres=spheres)
    robot = visual.robot
    if configurations is None:
        if problem is None:
            raise InputError("give a problem or configurations", where)
        configurations = [problem.start]
    q = as_configurations(configurations, robot.dof, where)
    from elmp.robot.description import robot_for

    with torch.no_grad():  # (the fingers where the problem holds them)
        kin = Kinematics(robot_for(problem, robot), torch.float64)
        F = kin.forward(torch.as_tensor(q, dtype=torch.float64)).numpy()
    frames = np.ascontiguousarray(F[:, list(visual.robot_index)])
    obstacles: tuple[Shape, ...] = ()
    tool: tuple[Shape, ...] = ()
    target = None
    tool_spheres = np.zeros((0, 4))
    tool_name = ""
    cloud = None
    if problem is not None:
        obstacles = tuple(s for s in map(shape_of, problem.scene.obstacles) if s is not None)
        if problem.scene.cloud is not None:
            pts = problem.scene.cloud.points
            if len(pts) > MAX_SHOWN_POINTS:
                pts = pts[np.random.default_rng(0).choice(len(pts), MAX_SHOWN_POINTS, replace=False)]
            cloud = np.asarray(pts, dtype=np.float64)
        if problem.tool is not None:
            tool = tuple(s for s in map(shape_of, problem.tool.primitives) if s is not None)
            tool_name = problem.tool.name
            if spheres:
                tool_spheres = np.asarray(problem.tool.spheres, dtype=np.float64)
        target = problem.target.matrix
    centre, radius = _bounds(frames, obstacles, tool, target, cloud)
    pid = None if problem is None else problem.id
    if label is None:
        label = (pid or "robot") + (f" · {planner}" if planner else "")
    return ViewData(
        label=label,
        problem_id=pid,
        env="" if problem is None else problem.env,
        planner=planner,
        dt=float(dt),
        configurations=q,
        frames=frames,
        obstacles=obstacles,
        tool=tool,
        tool_name=tool_name,
        target=target,
        tool_spheres=tool_spheres,
        centre=centre,
        radius=radius,
        verdict=verdict,
        cloud=cloud,
        times=_clock(times, len(q), where),
    )


def _clock(times, n: int, where: str) -> np.ndarray | None:
    """A trajectory's ``time_from_start`` as the playback clock: (n,) from 0, never decreasing,
    finite (else an InputError naming the field); None stays None."""
    if times is None:
        return None
    field = where.rsplit(".", 1)[0] + ".time_from_start" if "." in where else "time_from_start"
    try:
        t = np.asarray(times, dtype=np.float64)
    except (TypeError, ValueError):
        raise InputError("expected an array of numbers", field) from None
    if t.shape != (n,):
        raise InputError(f"expected {n} times (one per configuration), got shape {t.shape}", field)
    if not np.isfinite(t).all() or (n and abs(t[0]) > 1e-9) or (np.diff(t) < 0).any():
        raise InputError("must be finite, start at 0 and never decrease", field)
    return t


def _problem_list(problems) -> list[Problem]:
    if problems is None:
        return []
    if isinstance(problems, Problem):
        return [problems]
    return list(problems)


def build_views(
    problems,
    trajectories=None,
    *,
    spheres: bool = False,
    robot: RobotDescription | None = None,
) -> tuple[RobotVisual, list[ViewData]]:
    """Pair trajectories with problems and compute everything the viewers draw.

    ``problems``: a ProblemSet, a list of Problem, one Problem or None. ``trajectories``: None
    (each problem shown at its start), or a list whose items are :class:`~elmp.types.Trajectory`
    (matched to a problem by ``problem_id``; without problems the robot is shown alone) or arrays
    (T, dof) (matched to ``problems`` by position, so then both lists have the same length).
    One view per trajectory, in order."""
    visual = robot_visual(robot, spheres=spheres)
    plist = _problem_list(problems)
    by_id = {p.id: p for p in plist}
    if isinstance(trajectories, Trajectory) or (isinstance(trajectories, np.ndarray) and trajectories.ndim == 2):
        trajectories = [trajectories]
    if trajectories is None or len(trajectories) == 0:
        if not plist:
            raise InputError("nothing to show: give problems or trajectories", "trajectories")
        return visual, [
            view_data(p, None, visual=visual, spheres=spheres, where=f"problems[{i}]") for i, p in enumerate(plist)
        ]
    views = []
    for i, tr in enumerate(trajectories):
        where = f"trajectories[{i}]"
        if isinstance(tr, Trajectory):
            problem = None
            if plist:
                if tr.problem_id not in by_id:
                    raise InputError(
                        f"no problem with id {tr.problem_id!r} in the problem set "
                        f"({len(plist)} problems, e.g. {plist[0].id!r})",
                        f"{where}.problem_id",
                    )
                problem = by_id[tr.problem_id]
            views.append(
                view_data(
                    problem,
                    tr.configurations,
                    visual=visual,
                    dt=as_positive(tr.dt, f"{where}.dt"),
                    planner=tr.planner,
                    label=None if problem is not None else f"{tr.problem_id} (no problem file)",
                    spheres=spheres,
                    where=f"{where}.configurations",
                    verdict=verdict_of(tr, problem),
                    times=tr.extras.get("time_from_start"),
                )
            )
        else:
            if len(plist) != len(trajectories):
                raise InputError(
                    f"{len(trajectories)} joint paths given as arrays but {len(plist)} problems: arrays are "
                    "matched to problems by position (give Trajectory objects to match by problem_id)",
                    where,
                )
            views.append(view_data(plist[i], tr, visual=visual, spheres=spheres, where=where))
    return visual, views


def verdict_of(tr: Trajectory, problem: Problem | None) -> dict | None:
    """What the page says of a trajectory: its verified status, the first collision (waypoint,
    pair, and the index of the obstacle hit among the problem's shown obstacles) and the final
    errors; None when the trajectory was never verified."""
    r = tr.result
    if r is None:
        return None
    out = {"status": str(r.status), "success": r.success, "position_error": r.position_error,
           "rotation_error_deg": r.rotation_error_deg, "has_trajectory": tr.planned, "stage": tr.stage}  # fmt: skip
    col = r.collision
    if isinstance(col, dict) and "waypoint" in col:
        out["collision"] = {"waypoint": int(col["waypoint"]), "pair": [str(x) for x in col.get("pair", [])],
                            "kind": str(col.get("kind", ""))}  # fmt: skip
        if problem is not None and col.get("kind") == "env" and len(col.get("pair", [])) == 2:
            shown = [o for o in problem.scene.obstacles if shape_of(o) is not None]
            hit = [i for i, o in enumerate(shown) if (o.name or "") == col["pair"][1]]
            out["collision"]["obstacle"] = hit[0] if hit else None
            out["collision"]["cloud"] = col["pair"][1] == "point_cloud" and problem.scene.cloud is not None
    return out


# ----------------------------------------------------------------------------- trajectory files


def trajectory_from_dict(d, where: str = "trajectory", dof: int | None = None) -> Trajectory:
    """:meth:`elmp.types.Trajectory.from_dict` (kept under this name for the viewer's callers)."""
    return Trajectory.from_dict(d, where, dof)


def load_trajectories(path, dof: int | None = None) -> list[Trajectory]:
    """Read a trajectory file: one ``elmp.trajectory/1`` object, or a JSON list of them."""
    from elmp.files import read_json

    src = str(path)
    d = read_json(path, "trajectory file")
    try:
        if isinstance(d, list):
            if not d:
                raise InputError("expected at least one trajectory, got an empty list", "<root>")
            return [trajectory_from_dict(item, f"[{i}]", dof) for i, item in enumerate(d)]
        return [trajectory_from_dict(d, "", dof)]
    except InputError as e:
        raise e.with_source(src) from None


def linear_path(q0: Sequence[float], q1: Sequence[float], n: int) -> np.ndarray:
    """n waypoints (n, dof) from q0 to q1, evenly spaced in joint space."""
    s = np.linspace(0.0, 1.0, n)[:, None]
    return (1 - s) * np.asarray(q0, dtype=np.float64) + s * np.asarray(q1, dtype=np.float64)


__all__ = [
    "MAX_TRIANGLES",
    "TRAJECTORY_FORMAT",
    "MeshData",
    "RobotVisual",
    "Shape",
    "ViewData",
    "build_views",
    "decimate",
    "linear_path",
    "load_trajectories",
    "robot_visual",
    "shape_of",
    "trajectory_from_dict",
    "view_data",
]
