"""Importers of external problem sets: robometrics YAML and MoveIt scene + request YAML pairs.

Both produce :class:`~elmp.types.Problem` values in elmp's conventions (metres, radians,
quaternions w, x, y, z, obstacles in ``panda_link0``, target = TCP pose). Every error is an
:class:`~elmp.errors.InputError` naming the file and the field inside it.

robometrics (``robometrics_demo_set.yaml``, the cuRobo / MotionBenchMaker evaluation sets)
    Top-level keys are problem-set names, each a list of problems with ``start`` (7),
    ``goal_ik`` (a list of goal configurations), ``goal_pose`` (``frame``, ``position_xyz``,
    ``quaternion_wxyz``), ``obstacles`` (``cuboid``: name -> ``dims`` full sizes + ``pose``
    ``[x, y, z, qw, qx, qy, qz]``; ``cylinder``: name -> ``radius``, ``height`` full height,
    ``pose``; ``sphere``: name -> ``radius``, ``position`` or ``pose``) and ``world_frame``.

    The ``goal_pose`` convention, checked on the demo set by FK of ``goal_ik[0]``: it is the pose
    of ``panda_hand`` (its ``frame`` key says so), position + quaternion **w, x, y, z** -- FK of
    ``panda_hand`` at ``goal_ik[0]`` matches it to < 5e-7 m and < 7e-5 deg on all five problems,
    while reading the quaternion as x, y, z, w is off by ~180 deg. Our TCP is ``panda_hand`` +
    0.1034 m along the hand's z axis, so the imported ``target`` (= FK TCP pose of ``goal_ik[0]``)
    has the same orientation as ``goal_pose`` and a position 0.1034 m further along the hand's z
    axis. The original ``goal_pose`` (and the other ``goal_ik``) are kept in
    ``extras["robometrics"]``.

    The robot's stand: every problem of the sets carries ``cube_robot_stand``, a 0.3 x 0.25 x 0.8 m
    box centred at (-0.05, 0, -0.4) whose top face is the z = 0 plane of ``panda_link0`` -- the
    mount the robot is bolted onto. The base link's collision geometry reaches that plane (its
    convex hull touches it; its fitted spheres dip 2.5 cm below it), so a checker that tests
    ``panda_link0`` against the scene finds *every* configuration in collision and every problem
    ``start_invalid``. The stand is kept as an ordinary obstacle (the moving links and the tool
    can still hit it, e.g. reaching down behind the robot); instead, all of elmp's checkers (the
    planners' numba :class:`~elmp.robot.sphere_checker.SphereChecker`, the torch
    :meth:`~elmp.robot.model.RobotModel.env_distance`, the evaluation's
    :class:`~elmp.robot.mesh_checker.MeshCollisionChecker` and the pybullet cross-check) leave the
    robot's *static* links (:attr:`~elmp.robot.description.RobotDescription.static_links`: links
    no joint moves, i.e. ``panda_link0``) out of environment checks, since their contact with the
    scene is the same at every configuration and no motion can cause or avoid it; the base still
    counts for self-collision (the tool or hand hitting it). This is what the reference systems
    amount to: cuRobo's evaluation sphere set for the Panda (``franka_mesh.yml``) shrinks and lifts
    the two ``panda_link0`` spheres to radius 0.03 m at z = 0.085 m, clear of the stand, while
    robometrics' default spheres would put the base into the stand. None of elmp's own scene
    families comes within 13 cm of ``panda_link0`` (checked on 300 scenes of each), so the rule
    changes no verdict on generated problems.

MoveIt (MotionBenchMaker's ``sceneNNNN.yaml`` + ``requestNNNN.yaml``)
    The scene is a ``moveit_msgs/PlanningScene``: ``world.collision_objects`` with ``primitives``
    (``BOX`` dimensions = full sizes, ``CYLINDER`` = [height, radius], ``SPHERE`` = [radius];
    types as names in any case or as the shape_msgs numbers 1 box, 2 sphere, 3 cylinder),
    ``primitive_poses`` (orientation x, y, z, w, converted to w, x, y, z) and an optional object
    ``pose`` that the primitive poses are relative to (T_base_prim = T_base_obj @ T_obj_prim).
    Positions / orientations may be lists or ``{x, y, z(, w)}`` mappings. Frames other than the
    base (``panda_link0``, ``world`` or empty) are refused unless the scene's
    ``fixed_frame_transforms`` states an identity transform from the base to that frame.
    The request is a ``moveit_msgs/MotionPlanRequest``: the start is
    ``start_state.joint_state`` (the arm joints picked by name, fingers ignored; the scene's
    ``robot_state`` is used when the request has none) and the goal is the first of
    ``goal_constraints``, which must hold ``joint_constraints`` for every arm joint; the target
    is the FK TCP pose of the goal joints.

Joint values outside the datasheet limits by at most ``clip_tol`` (default 1e-6 rad, e.g.
float32 rounding) are clipped onto the limits, and the clipped fields are listed in
``extras["clipped_to_limits"]``; larger violations raise an InputError naming the field.

:func:`check_imported` (run by ``elmp import-problems`` unless ``--no-check``) judges the start and
the goal configuration of every imported problem with the evaluation's mesh checker (a colliding
start or goal makes a problem unusable: *rejected*, with the reason) and with the planners' sphere
model at their 1 cm margin (more conservative; a problem valid for the mesh checker may still be
refused by a planner as ``start_invalid`` / ``goal_invalid``), and records the verdict in
``extras["import_check"]``.
"""

from __future__ import annotations

import math
import os
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from elmp.errors import InputError, as_float, as_positive, as_vector, require_key, require_mapping
from elmp.files import read_text
from elmp.geometry.primitives import Box, Cylinder, Sphere
from elmp.geometry.transforms import matrix_to_pose_np, pose_to_matrix_np, rotation_angle_between_np
from elmp.problems.io import ProblemSet
from elmp.timing import check_scale
from elmp.types import Pose, Problem, Scene

#: frames accepted as the robot base frame (obstacles are in ``panda_link0``)
BASE_FRAMES = frozenset({"", "world", "panda_link0"})
IMPORT_FORMATS = ("robometrics", "moveit")
DEFAULT_CLIP_TOL = 1e-6


# ----------------------------------------------------------------------------- helpers


def _robot(robot):
    from elmp.robot.description import default_robot, get_robot

    if robot is None:
        return default_robot()
    if isinstance(robot, str):
        return get_robot(robot)
    return robot


def _is_base_frame(frame: str) -> bool:
    return frame.lstrip("/") in BASE_FRAMES


def _load_yaml(path):
    """Parse a YAML file; InputError naming the file (and line/column of a syntax error).

    Anchors and aliases are refused before anything is built: no scene or problem format needs
    them, and nested aliases expand exponentially (a few KB of "billion laughs" YAML would
    become gigabytes in memory)."""
    import yaml

    text = read_text(path, "YAML file")
    loader = getattr(yaml, "CSafeLoader", yaml.SafeLoader)
    try:
        for ev in yaml.parse(text, Loader=loader):  # events only: nothing is expanded
            if isinstance(ev, yaml.AliasEvent) or getattr(ev, "anchor", None) is not None:
                m = ev.start_mark
                raise InputError(f"YAML anchors and aliases are not accepted (line {m.line + 1}, column "
                                 f"{m.column + 1})", source=str(path))  # fmt: skip
        return yaml.load(text, Loader=loader)  # noqa: S506 - a safe loader
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None) or getattr(e, "context_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark is not None else ""
        problem = getattr(e, "problem", None) or str(e).splitlines()[0]
        raise InputError(f"not valid YAML: {problem}{where}", source=str(path)) from None


def _join(where: str, key) -> str:
    if isinstance(key, int):
        return f"{where}[{key}]"
    return f"{where}.{key}" if where else str(key)


def _require_list(obj, where: str, nonempty: bool = False) -> list:
    if isinstance(obj, (str, bytes)) or not isinstance(obj, Sequence):
        raise InputError(f"expected a list, got {type(obj).__name__}", where or "<root>")
    if nonempty and not obj:
        raise InputError("expected a non-empty list", where)
    return list(obj)


def _quat_wxyz(q, where: str, order: str, tol: float = 1e-3) -> tuple[float, float, float, float]:
    """A unit quaternion given in ``order`` ("wxyz" or "xyzw"), returned as w, x, y, z."""
    v = as_vector(q, 4, where)
    n = math.sqrt(sum(c * c for c in v))
    if n == 0.0 and order == "xyzw":  # MoveIt treats an all-zero quaternion as the identity
        return (1.0, 0.0, 0.0, 0.0)
    if abs(n - 1.0) > tol:
        names = ", ".join(order)
        raise InputError(f"quaternion ({names}) must have unit norm, got norm {n:.6g}", where)
    v = tuple(c / n for c in v)
    return v if order == "wxyz" else (v[3], v[0], v[1], v[2])  # type: ignore[return-value]


def _vec_or_mapping(obj, keys: str, where: str) -> tuple[float, ...]:
    """A vector given as a list or as a ROS-style mapping {x: .., y: .., ...}."""
    if isinstance(obj, Mapping):
        return tuple(as_float(require_key(obj, k, where), _join(where, k)) for k in keys)
    return as_vector(obj, len(keys), where)


def _fit_limits(q, robot, where: str, clip_tol: float, clipped: list[str], index_fields=None):
    """Check q against the robot's limits: clip violations <= clip_tol (recording the field in
    ``clipped``), raise for larger ones. ``index_fields[j]`` is the file field of joint j."""
    q = np.asarray(q, dtype=np.float64)
    out = np.clip(q, robot.lower, robot.upper)
    for j in range(robot.dof):
        f = index_fields[j] if index_fields is not None else f"{where}[{j}]"
        excess = max(robot.lower[j] - q[j], q[j] - robot.upper[j])
        if excess > clip_tol:
            raise InputError(
                f"joint {robot.joint_names[j]} = {q[j]:.6f} outside limits "
                f"[{robot.lower[j]:.4f}, {robot.upper[j]:.4f}] by {excess:.3g}",
                f,
            )
        if excess > 0.0:
            clipped.append(f)
    return tuple(float(x) for x in out)


class _FK:
    """FK of the TCP (and other frames) in float64, built once per import."""

    def __init__(self, robot):
        import torch

        from elmp.robot.kinematics import Kinematics

        self._torch = torch
        self.robot = robot
        self.kin = Kinematics(robot, torch.float64)

    def frames(self, qs, name: str) -> np.ndarray:
        """qs (B, dof) -> T_base_frame (B, 4, 4) as numpy."""
        q = self._torch.as_tensor(np.asarray(qs, dtype=np.float64).reshape(-1, self.robot.dof))
        return self.kin.frame(q, name).numpy()

    def tcp_pose(self, q) -> Pose:
        return Pose.from_matrix(self.frames([q], self.robot.tcp)[0])

    def tcp_from(self, link: str) -> np.ndarray | None:
        """T_link_tcp (4, 4) when ``link`` moves rigidly with the TCP (the same at any q), else None."""
        r = self.robot
        q0, q1 = np.asarray(r.neutral), np.clip(np.asarray(r.neutral) + 0.3, r.lower, r.upper)
        a = np.linalg.inv(self.frames([q0], link)[0]) @ self.frames([q0], r.tcp)[0]
        b = np.linalg.inv(self.frames([q1], link)[0]) @ self.frames([q1], r.tcp)[0]
        return a if np.abs(a - b).max() < 1e-9 else None


def _check_robot_name(d: Mapping, key: str, robot, where: str) -> None:
    name = d.get(key)
    if isinstance(name, str) and name and robot.name not in name.lower():
        raise InputError(f"the file is for robot {name!r}, not {robot.name!r}", _join(where, key))


# ----------------------------------------------------------------------------- robometrics


def _robometrics_obstacles(obs, where: str) -> tuple:
    if obs is None:
        return ()
    obs = require_mapping(obs, where)
    prims: list = []
    for kind, group in obs.items():
        gw = _join(where, kind)
        if group is None:
            continue
        group = require_mapping(group, gw)
        for name, o in group.items():
            ow = _join(gw, name)
            o = require_mapping(o, ow)
            if kind == "cuboid":
                dims = as_vector(require_key(o, "dims", ow), 3, f"{ow}.dims")
                for k, v in enumerate(dims):
                    as_positive(v, f"{ow}.dims[{k}]")
                pose = as_vector(require_key(o, "pose", ow), 7, f"{ow}.pose")
                q = _quat_wxyz(pose[3:], f"{ow}.pose[3:7]", "wxyz")
                prims.append(Box(pose[:3], q, tuple(0.5 * v for v in dims), str(name)))
            elif kind == "cylinder":
                r = as_positive(require_key(o, "radius", ow), f"{ow}.radius")
                h = as_positive(require_key(o, "height", ow), f"{ow}.height")
                pose = as_vector(require_key(o, "pose", ow), 7, f"{ow}.pose")
                q = _quat_wxyz(pose[3:], f"{ow}.pose[3:7]", "wxyz")
                prims.append(Cylinder(pose[:3], q, r, h, str(name)))
            elif kind == "sphere":
                r = as_positive(require_key(o, "radius", ow), f"{ow}.radius")
                if "position" in o:
                    c = as_vector(o["position"], 3, f"{ow}.position")
                else:
                    c = as_vector(require_key(o, "pose", ow), 7, f"{ow}.pose")[:3]
                prims.append(Sphere(c, (1.0, 0.0, 0.0, 0.0), r, str(name)))
            else:
                raise InputError(f"unsupported obstacle type {kind!r} (supported: cuboid, cylinder, sphere)", gw)
    return tuple(prims)


def import_robometrics(path, robot=None, clip_tol: float = DEFAULT_CLIP_TOL) -> list[Problem]:
    """Problems of a robometrics YAML file: id ``"{set}-{index:04d}"``, env ``"external/{set}"``,
    no tool, target = FK TCP pose of ``goal_ik[0]``, goal_configuration = ``goal_ik[0]``."""
    robot = _robot(robot)
    src = str(path)
    try:
        doc = _load_yaml(path)
        doc = require_mapping(doc, "")
        if not doc:
            raise InputError("the file holds no problem sets", "<root>")
        entries = []  # (set name, index, where, start, goal, scene, extras)
        for set_name, items in doc.items():
            set_name = str(set_name)
            items = _require_list(items, set_name)
            for i, e in enumerate(items):
                w = f"{set_name}[{i}]"
                e = require_mapping(e, w)
                frame = e.get("world_frame", "panda_link0")
                if not isinstance(frame, str) or not _is_base_frame(frame):
                    raise InputError(f"world frame {frame!r} is not the robot base (panda_link0)", f"{w}.world_frame")
                clipped: list[str] = []
                start = as_vector(require_key(e, "start", w), robot.dof, f"{w}.start")
                start = _fit_limits(start, robot, f"{w}.start", clip_tol, clipped)
                goals = _require_list(require_key(e, "goal_ik", w), f"{w}.goal_ik", nonempty=True)
                goal = as_vector(goals[0], robot.dof, f"{w}.goal_ik[0]")
                goal = _fit_limits(goal, robot, f"{w}.goal_ik[0]", clip_tol, clipped)
                scene = Scene(_robometrics_obstacles(e.get("obstacles"), f"{w}.obstacles"))
                extras: dict = {
                    "source": {"format": "robometrics", "file": os.path.basename(src), "set": set_name, "index": i},
                    "robometrics": {k: v for k, v in e.items() if k not in ("start", "obstacles")},
                }
                if clipped:
                    extras["clipped_to_limits"] = clipped
                entries.append((set_name, i, w, start, goal, scene, extras))
        fk = _FK(robot)
        T_tcp = fk.frames([g for *_, g, _, _ in entries], robot.tcp) if entries else np.zeros((0, 4, 4))
        problems = []
        for (set_name, i, w, start, goal, scene, extras), T in zip(entries, T_tcp, strict=True):
            _note_goal_pose_error(extras, fk, goal, w)
            problems.append(
                Problem(
                    id=f"{set_name}-{i:04d}",
                    env=f"external/{set_name}",
                    scene=scene,
                    tool=None,
                    start=start,
                    target=Pose.from_matrix(T),
                    hard=False,
                    goal_configuration=goal,
                    extras=extras,
                )
            )
        return problems
    except InputError as e:
        raise e.with_source(src) from None


def _note_goal_pose_error(extras: dict, fk: _FK, goal, where: str) -> None:
    """Record how far FK(goal_ik[0]) of the goal pose's own frame is from ``goal_pose``."""
    gp = extras["robometrics"].get("goal_pose")
    if not isinstance(gp, Mapping):
        return
    frame = gp.get("frame", "panda_hand")
    if frame not in fk.robot.frame_names or "position_xyz" not in gp or "quaternion_wxyz" not in gp:
        return
    pos = as_vector(gp["position_xyz"], 3, f"{where}.goal_pose.position_xyz")
    q = _quat_wxyz(gp["quaternion_wxyz"], f"{where}.goal_pose.quaternion_wxyz", "wxyz")
    T = fk.frames([goal], frame)[0]
    T_goal = pose_to_matrix_np(pos, q)
    extras["goal_pose_fk_error"] = {
        "frame": frame,
        "position_m": float(np.linalg.norm(T[:3, 3] - T_goal[:3, 3])),
        "orientation_rad": float(rotation_angle_between_np(T[:3, :3], T_goal[:3, :3])),
    }


# ----------------------------------------------------------------------------- MoveIt

_SHAPES = {
    "box": "box",
    "1": "box",
    "sphere": "sphere",
    "2": "sphere",
    "cylinder": "cylinder",
    "3": "cylinder",
    "cone": "cone",
    "4": "cone",
}
_ADD_OPERATIONS = {None, 0, 2, "0", "2", "\0", "\x02", "add", "append"}
_APPEND_OPERATIONS = {2, "2", "\x02", "append"}


def _ros_pose(d, where: str) -> np.ndarray:
    """T (4,4) of a geometry_msgs/Pose; orientation x, y, z, w (missing: identity)."""
    d = require_mapping(d, where)
    p = _vec_or_mapping(require_key(d, "position", where), "xyz", f"{where}.position")
    o = d.get("orientation")
    if o is None:
        q = (1.0, 0.0, 0.0, 0.0)
    elif isinstance(o, Mapping):
        q = _quat_wxyz(_vec_or_mapping(o, "xyzw", f"{where}.orientation"), f"{where}.orientation", "xyzw")
    else:
        q = _quat_wxyz(o, f"{where}.orientation", "xyzw")
    return pose_to_matrix_np(p, q)


def _floats(line: str, n: int | None, where: str) -> list[float]:
    parts = line.split()
    if n is not None and len(parts) != n:
        raise InputError(f"expected {n} numbers, got {line.strip()!r}", where)
    try:
        out = [float(v) for v in parts]
    except ValueError:
        raise InputError(f"expected numbers, got {line.strip()!r}", where) from None
    if not all(math.isfinite(v) for v in out):
        raise InputError(f"expected finite numbers, got {line.strip()!r}", where)
    return out


def parse_scene_text(text: str) -> dict:
    """An RViz / MoveIt ``.scene`` text file (``PlanningScene::saveGeometryToStream``; the format
    before and after object poses were added) -> the planning-scene mapping of the YAML importer
    (``{"name", "world": {"collision_objects": [...]}}``). Fields are named ``line N``."""
    lines = text.splitlines()
    pos = 0

    def take(what: str) -> tuple[str, str]:
        nonlocal pos
        while pos < len(lines) and not lines[pos].strip():
            pos += 1
        if pos >= len(lines):
            raise InputError(f"the file ends where {what} was expected (no closing '.')", f"line {pos + 1}")
        pos += 1
        return lines[pos - 1].strip(), f"line {pos}"

    name, _ = take("the scene name")
    later = [ln.strip() for ln in lines[pos:] if ln.strip()]
    stars = [i for i, ln in enumerate(later) if ln.startswith("*")]
    new_format = bool(stars) and stars[0] + 1 < len(later) and " " in later[stars[0] + 1]  # (an object pose line)
    objects = []
    while True:
        line, w = take("'* <object id>' or '.'")
        if line == ".":
            break
        if not line.startswith("*"):
            raise InputError(f"expected '* <object id>' or '.', got {line!r}", w)
        oid = line[1:].strip() or f"object{len(objects)}"
        obj: dict = {"id": oid, "operation": "ADD", "primitives": [], "primitive_poses": [], "meshes": [],
                     "mesh_poses": []}  # fmt: skip
        if new_format:
            p_line, pw = take("the object position")
            q_line, qw = take("the object orientation")
            obj["pose"] = {"position": _floats(p_line, 3, pw), "orientation": _floats(q_line, 4, qw)}
        n_line, nw = take("the number of shapes")
        try:
            n = int(n_line)
        except ValueError:
            raise InputError(f"expected the number of shapes, got {n_line!r}", nw) from None
        if not 0 <= n <= 10_000:
            raise InputError(f"expected 0..10000 shapes, got {n}", nw)
        for _ in range(n):
            kind, kw = take("a shape type")
            kind = kind.lower()
            if kind == "mesh":
                counts, cw = take("the mesh's vertex and triangle counts")
                nv, nt = (int(v) for v in _floats(counts, 2, cw))
                if not (0 < nv <= 1_000_000 and 0 <= nt <= 2_000_000):
                    raise InputError(f"implausible mesh size {nv} vertices, {nt} triangles", cw)
                verts = [_floats(take("a vertex")[0], 3, f"line {pos}") for _ in range(nv)]
                for _ in range(nt):
                    take("a triangle")
                shape_target, pose_target = obj["meshes"], obj["mesh_poses"]
                shape_target.append({"vertices": [dict(zip("xyz", v)) for v in verts]})
            elif kind in ("box", "cylinder", "sphere", "cone"):
                dims_line, dw = take(f"the {kind}'s dimensions")
                dims = _floats(dims_line, {"box": 3, "sphere": 1}.get(kind, 2), dw)
                if kind in ("cylinder", "cone"):  # the text gives radius, length; the message [height, radius]
                    dims = [dims[1], dims[0]]
                obj["primitives"].append({"type": kind, "dimensions": dims})
                pose_target = obj["primitive_poses"]
            else:
                raise InputError(f"unknown shape {kind!r} (box, cylinder, sphere, cone, mesh)", kw)
            p_line, pw = take("the shape position")
            q_line, qw = take("the shape orientation")
            pose_target.append({"position": _floats(p_line, 3, pw), "orientation": _floats(q_line, 4, qw)})
            take("the shape colour")
        if new_format:
            s_line, sw = take("the number of subframes")
            try:
                n_sub = int(s_line)
            except ValueError:
                raise InputError(f"expected the number of subframes, got {s_line!r}", sw) from None
            for _ in range(max(0, n_sub)):
                take("a subframe name"), take("a subframe position"), take("a subframe orientation")
        objects.append(obj)
    return {"name": name, "world": {"collision_objects": objects}}


def _load_scene(path) -> Mapping:
    """A planning scene: YAML (a moveit_msgs/PlanningScene) or an RViz ``.scene`` text file."""
    if str(path).endswith(".scene"):
        try:
            return parse_scene_text(read_text(path, "scene file"))
        except InputError as e:
            raise e.with_source(str(path)) from None
    d = _load_yaml(path)
    if isinstance(d, str):
        raise InputError("the file is text, not a YAML planning scene; an RViz scene file must end in .scene",
                         "<root>")  # fmt: skip
    return require_mapping(d, "")


def _identity_fixed_frames(scene: Mapping) -> set[str]:
    """Frames that ``fixed_frame_transforms`` states to be the base frame (identity transform)."""
    out = set()
    fft = scene.get("fixed_frame_transforms") or []
    if not isinstance(fft, list):
        return out
    for t in fft:
        if not isinstance(t, Mapping):
            continue
        header = t.get("header")
        parent = (header.get("frame_id") or "") if isinstance(header, Mapping) else ""
        child = t.get("child_frame_id")
        tr = t.get("transform")
        if not isinstance(child, str) or not isinstance(tr, Mapping) or not _is_base_frame(str(parent)):
            continue
        try:
            p = np.asarray(_vec_or_mapping(tr.get("translation", [0, 0, 0]), "xyz", ""))
            r = _vec_or_mapping(tr.get("rotation", [0, 0, 0, 1]), "xyzw", "")
            q = np.asarray(_quat_wxyz(r, "", "xyzw"))
        except InputError:
            continue
        if np.abs(p).max() <= 1e-9 and abs(abs(q[0]) - 1.0) <= 1e-9:
            out.add(child.lstrip("/"))
    return out


def _object_primitives(o: Mapping, ow: str, oid: str, T_frame: np.ndarray, warnings: list) -> list:
    """The primitives of one moveit_msgs/CollisionObject, posed by ``T_frame`` @ object pose @
    primitive pose. Meshes (shape_msgs/Mesh: vertices, triangles) become their oriented bounding
    box — conservative for collision — with a warning naming them."""
    T_obj = T_frame @ (_ros_pose(o["pose"], f"{ow}.pose") if o.get("pose") is not None else np.eye(4))
    shapes = _require_list(o.get("primitives") or [], f"{ow}.primitives")
    poses = _require_list(o.get("primitive_poses") or [], f"{ow}.primitive_poses")
    if len(poses) != len(shapes):
        raise InputError(f"{len(shapes)} primitives but {len(poses)} primitive_poses", f"{ow}.primitive_poses")
    meshes = _require_list(o.get("meshes") or [], f"{ow}.meshes")
    mesh_poses = _require_list(o.get("mesh_poses") or [], f"{ow}.mesh_poses")
    if meshes and len(mesh_poses) != len(meshes):
        raise InputError(f"{len(meshes)} meshes but {len(mesh_poses)} mesh_poses", f"{ow}.mesh_poses")
    n = len(shapes) + len(meshes)
    prims: list = []
    for k, (sh, ps) in enumerate(zip(shapes, poses, strict=True)):
        sw = f"{ow}.primitives[{k}]"
        sh = require_mapping(sh, sw)
        kind_raw = require_key(sh, "type", sw)
        kind = _SHAPES.get(str(kind_raw).strip().lower())
        if kind is None or kind == "cone":
            raise InputError(f"unsupported primitive type {kind_raw!r} (supported: box, cylinder, sphere)",
                             f"{sw}.type")  # fmt: skip
        dims = require_key(sh, "dimensions", sw)
        dw = f"{sw}.dimensions"
        c, q = matrix_to_pose_np(T_obj @ _ros_pose(ps, f"{ow}.primitive_poses[{k}]"))
        c, q = tuple(c.tolist()), tuple(q.tolist())
        name = oid if n == 1 else f"{oid}/{k}"
        if kind == "box":
            v = as_vector(dims, 3, dw)
            prims.append(Box(c, q, tuple(0.5 * as_positive(x, f"{dw}[{j}]") for j, x in enumerate(v)), name))
        elif kind == "cylinder":  # [height, radius]
            v = as_vector(dims, 2, dw)
            prims.append(Cylinder(c, q, as_positive(v[1], f"{dw}[1]"), as_positive(v[0], f"{dw}[0]"), name))
        else:
            v = as_vector(dims, 1, dw)
            prims.append(Sphere(c, (1.0, 0.0, 0.0, 0.0), as_positive(v[0], f"{dw}[0]"), name))
    for k, (m, mp) in enumerate(zip(meshes, mesh_poses)):
        mw = f"{ow}.meshes[{k}]"
        box = _mesh_box(require_mapping(m, mw), mw)
        T = T_obj @ _ros_pose(mp, f"{ow}.mesh_poses[{k}]") @ box[0]
        c, q = matrix_to_pose_np(T)
        name = oid if n == 1 else f"{oid}/mesh{k}"
        prims.append(Box(tuple(c.tolist()), tuple(q.tolist()), box[1], name))
        size = np.round(2 * np.array(box[1]), 3).tolist()
        warnings.append(f"{mw} ({oid}): a mesh, imported as its oriented bounding box {size} m")
    return prims


def _clean(T: np.ndarray) -> np.ndarray:
    """Round away the 1e-17 noise of composed transforms (files stay readable)."""
    return np.where(np.abs(T) < 1e-12, 0.0, T)


def _mesh_box(m: Mapping, where: str) -> tuple[np.ndarray, tuple[float, float, float]]:
    """(T_mesh_box, half extents) of a shape_msgs/Mesh's oriented bounding box (trimesh)."""
    import trimesh

    verts = _require_list(require_key(m, "vertices", where), f"{where}.vertices", nonempty=True)
    V = np.array([_vec_or_mapping(v, "xyz", f"{where}.vertices[{i}]") for i, v in enumerate(verts)], dtype=np.float64)
    if len(V) < 4:
        raise InputError(f"a mesh needs at least 4 vertices, got {len(V)}", f"{where}.vertices")
    obb = trimesh.PointCloud(V).bounding_box_oriented
    he = tuple(float(max(x / 2, 1e-4)) for x in obb.primitive.extents)
    return np.asarray(obb.primitive.transform, dtype=np.float64), he


def _attached_tool(scene: Mapping, robot, fk, warnings: list):
    """robot_state.attached_collision_objects on links rigidly held at the TCP (the hand, fingers,
    flange) -> one Tool in the TCP frame; objects on other links are ignored with a warning, and so
    is a touch_links list that differs from the links elmp lets a tool touch."""
    from elmp.tools.tool import Tool

    rs = scene.get("robot_state")
    atts = rs.get("attached_collision_objects") if isinstance(rs, Mapping) else None
    if not atts:
        return None
    aw = "robot_state.attached_collision_objects"
    atts = _require_list(atts, aw)
    q0 = robot.neutral
    T_tcp = fk.frames([q0], robot.tcp)[0]

    def rigid(link: str) -> bool:  # the link's pose relative to the TCP is the same at any q
        return fk.tcp_from(link) is not None

    prims: list = []
    names = []
    for i, a in enumerate(atts):
        w = f"{aw}[{i}]"
        a = require_mapping(a, w)
        link = str(require_key(a, "link_name", w)).lstrip("/")
        obj = require_mapping(require_key(a, "object", w), f"{w}.object")
        oid = str(obj.get("id", f"attached{i}"))
        if link not in robot.frame_names or not rigid(link):
            warnings.append(f"{w} ({oid}): attached to {link!r}, which does not move rigidly with the TCP; ignored")
            continue
        header = obj.get("header")
        frame = (header.get("frame_id") if isinstance(header, Mapping) else None) or link
        frame = str(frame).lstrip("/")
        try:
            T_frame = np.linalg.inv(T_tcp) @ fk.frames([q0], frame)[0]  # T_tcp_frame, fixed for a rigid link
        except KeyError:
            raise InputError(f"unknown frame {frame!r}", f"{w}.object.header.frame_id") from None
        prims.extend(_object_primitives(obj, f"{w}.object", oid, _clean(T_frame), warnings))
        names.append(oid)
        touch_raw = _require_list(a.get("touch_links") or [], f"{w}.touch_links")
        touch = {str(t).lstrip("/") for t in touch_raw}
        allowed = set(robot.tool_allowed_links)
        if touch and touch != allowed:
            warnings.append(f"{w}.touch_links ({oid}): {sorted(touch)}; elmp lets a tool touch {sorted(allowed)} "
                            "and no other link")  # fmt: skip
    if not prims:
        return None
    return Tool("+".join(names), tuple(prims), family="moveit", extras={"attached_to": "tcp"})


def _moveit_obstacles(scene: Mapping, where: str, warnings: list | None = None) -> tuple:
    warnings = [] if warnings is None else warnings
    world = scene.get("world")
    if world is None:  # every planning scene has one (maybe empty): a truncated file, or another format
        raise InputError("the scene has no 'world': not a MoveIt planning scene (truncated, or another format?)",
                         _join(where, "world"))  # fmt: skip
    world = require_mapping(world, _join(where, "world"))
    objs = world.get("collision_objects")
    if objs is None:
        return ()
    ow_all = _join(where, "world.collision_objects")
    objs = _require_list(objs, ow_all)
    identity_frames = _identity_fixed_frames(scene)
    prims: list = []
    seen: dict[str, str] = {}
    for i, o in enumerate(objs):
        ow = f"{ow_all}[{i}]"
        o = require_mapping(o, ow)
        oid = str(o.get("id", f"object{i}"))
        op = o.get("operation")
        op_key = op.lower() if isinstance(op, str) else op
        if op_key not in _ADD_OPERATIONS:
            raise InputError(
                f"unsupported operation {op!r}; only ADD / APPEND objects can be imported", f"{ow}.operation"
            )
        if oid in seen and op_key not in _APPEND_OPERATIONS:  # (APPEND adds shapes to an object; ADD twice: a slip)
            raise InputError(f"object id {oid!r} is added twice (also at {seen[oid]}); give each object its own id, "
                             "or APPEND to it", f"{ow}.id")  # fmt: skip
        seen.setdefault(oid, ow)
        header = o.get("header")
        frame = ""
        if header is not None:
            header = require_mapping(header, f"{ow}.header")
            frame = header.get("frame_id") or ""
            if not isinstance(frame, str):
                raise InputError(f"expected a frame name, got {frame!r}", f"{ow}.header.frame_id")
        if not _is_base_frame(frame) and frame.lstrip("/") not in identity_frames:
            raise InputError(
                f"frame {frame!r} is not the robot base (panda_link0 / world) and the scene states no "
                "identity transform for it in fixed_frame_transforms",
                f"{ow}.header.frame_id",
            )
        if o.get("planes"):
            raise InputError("planes are not supported (box, cylinder and sphere primitives, meshes)", f"{ow}.planes")
        prims.extend(_object_primitives(o, ow, oid, np.eye(4), warnings))
    return tuple(prims)


def _arm_joints(js, robot, where: str, clip_tol: float, clipped: list[str]) -> tuple[float, ...]:
    """The robot's arm joints, picked by name from a sensor_msgs/JointState."""
    js = require_mapping(js, where)
    names = _require_list(require_key(js, "name", where), f"{where}.name")
    pos = _require_list(require_key(js, "position", where), f"{where}.position")
    if len(pos) != len(names):
        raise InputError(f"{len(names)} joint names but {len(pos)} positions", f"{where}.position")
    idx = {}
    for k, n in enumerate(names):
        idx.setdefault(str(n), k)
    missing = [n for n in robot.joint_names if n not in idx]
    if missing:
        raise InputError(f"missing arm joints {missing}", f"{where}.name")
    fields = [f"{where}.position[{idx[n]}]" for n in robot.joint_names]
    q = [as_float(pos[idx[n]], f) for n, f in zip(robot.joint_names, fields, strict=True)]
    return _fit_limits(q, robot, where, clip_tol, clipped, fields)


def _gripper_opening(js, where: str, robot, warnings: list) -> float | None:
    """The finger joints of a sensor_msgs/JointState -> the problem's ``gripper_opening`` (m per
    finger, as given; a warning outside the URDF's range, or where the fingers differ), or None
    when the state names none."""
    if not isinstance(js, Mapping) or not robot.gripper_frames:
        return None
    if not js.get("name"):
        return None
    names = [str(n) for n in _require_list(js["name"], f"{where}.name")]
    pos = _require_list(js.get("position") or [], f"{where}.position")
    joints = [n for n in names if "finger_joint" in n]
    if not joints or len(pos) != len(names):
        return None
    vals = [as_float(pos[names.index(n)], f"{where}.position[{names.index(n)}]") for n in joints]
    g = vals[0]
    if max(vals) - min(vals) > 1e-6:
        g = max(vals)
        warnings.append(f"{where}: the fingers stand at {vals} m; both taken at {g} (the wider, conservative)")
    lo, hi = robot.gripper_range or (0.0, float("inf"))
    if not lo - 1e-9 <= g <= hi + 1e-9:
        warnings.append(f"{where}: finger opening {g} m lies outside the URDF's [{lo}, {hi}] m; kept as given")
    from elmp.types import MAX_GRIPPER_OPENING

    if not 0.0 <= g <= MAX_GRIPPER_OPENING:
        raise InputError(f"a finger opening of {g} m is no gripper's (0 to {MAX_GRIPPER_OPENING} m)",
                         f"{where}.position[{names.index(joints[0])}]")  # fmt: skip
    return float(g)


def _allowed_contacts(scene: Mapping) -> list[list[str]]:
    """A planning scene's ``allowed_collision_matrix`` -> the [name, name] pairs it allows (a
    default entry that allows a name with everything: [name, "*"])."""
    acm = scene.get("allowed_collision_matrix")
    if not isinstance(acm, Mapping):
        return []
    w = "allowed_collision_matrix"
    names = [str(n) for n in _require_list(acm.get("entry_names") or [], f"{w}.entry_names")]
    rows = _require_list(acm.get("entry_values") or [], f"{w}.entry_values")
    if len(rows) != len(names):
        raise InputError(f"{len(names)} entry_names but {len(rows)} entry_values", f"{w}.entry_values")
    out: set[tuple[str, str]] = set()
    for i, row in enumerate(rows):
        rw = f"{w}.entry_values[{i}]"
        enabled = _require_list(require_mapping(row, rw).get("enabled") or [], f"{rw}.enabled")
        if len(enabled) != len(names):
            raise InputError(f"{len(enabled)} values for {len(names)} entries", f"{rw}.enabled")
        for j, e in enumerate(enabled):
            if e is True and i != j:
                out.add(tuple(sorted((names[i], names[j]))))
    dn = [str(n) for n in _require_list(acm.get("default_entry_names") or [], f"{w}.default_entry_names")]
    dv = _require_list(acm.get("default_entry_values") or [], f"{w}.default_entry_values")
    if len(dv) != len(dn):
        raise InputError(f"{len(dn)} default_entry_names but {len(dv)} default_entry_values",
                         f"{w}.default_entry_values")  # fmt: skip
    out |= {(n, "*") for n, v in zip(dn, dv) if v is True}
    return [list(p) for p in sorted(out)]


def _goal_joints(gc: Mapping, gw: str, robot, clip_tol: float, clipped: list[str]) -> tuple[float, ...]:
    jcs = _require_list(gc.get("joint_constraints"), f"{gw}.joint_constraints")
    by_name: dict[str, tuple[float, str]] = {}
    for k, jc in enumerate(jcs):
        jw = f"{gw}.joint_constraints[{k}]"
        jc = require_mapping(jc, jw)
        n = str(require_key(jc, "joint_name", jw))
        pw = f"{jw}.position"
        if n in by_name:
            raise InputError(f"joint {n!r} is constrained twice (also at {by_name[n][1]})", f"{jw}.joint_name")
        by_name[n] = (as_float(require_key(jc, "position", jw), pw), pw)
    missing = [n for n in robot.joint_names if n not in by_name]
    if missing:
        raise InputError(f"missing arm joints {missing}", f"{gw}.joint_constraints")
    q = [by_name[n][0] for n in robot.joint_names]
    fields = [by_name[n][1] for n in robot.joint_names]
    return _fit_limits(q, robot, f"{gw}.joint_constraints", clip_tol, clipped, fields)


def _one(gc: Mapping, key: str, gw: str) -> tuple[Mapping, str]:
    if not gc.get(key):
        other = "orientation" if key.startswith("position") else "position"
        raise InputError(f"a pose goal needs a {key[:-1].replace('_', ' ')} beside its {other} constraint",
                         f"{gw}.{key}")  # fmt: skip
    items = _require_list(gc.get(key), f"{gw}.{key}", nonempty=True)
    if len(items) > 1:
        raise InputError(f"{len(items)} {key}; elmp plans to one pose (give one position and one orientation "
                         "constraint on one link)", f"{gw}.{key}")  # fmt: skip
    return require_mapping(items[0], f"{gw}.{key}[0]"), f"{gw}.{key}[0]"


def _base_frame_of(c: Mapping, cw: str, fixed: set[str]) -> None:
    header = c.get("header")
    frame = str((header.get("frame_id") if isinstance(header, Mapping) else None) or "").lstrip("/")
    if frame and not _is_base_frame(frame) and frame not in fixed:
        raise InputError(f"frame {frame!r} is not the robot base (panda_link0)", f"{cw}.header.frame_id")


def _goal_pose(gc: Mapping, gw: str, robot, fk, fixed: set[str]) -> tuple[Pose, dict]:
    """A pose goal (one position + one orientation constraint on one link, in the base frame) ->
    the TCP target and what the request asked (link, offset, tolerances)."""
    pc, pw = _one(gc, "position_constraints", gw)
    oc, ow = _one(gc, "orientation_constraints", gw)
    _base_frame_of(pc, pw, fixed)
    _base_frame_of(oc, ow, fixed)
    link = str(require_key(pc, "link_name", pw)).lstrip("/")
    olink = str(require_key(oc, "link_name", ow)).lstrip("/")
    if olink != link:
        raise InputError(f"the orientation constraint is on {olink!r}, the position constraint on {link!r}: "
                         "constrain one link", f"{ow}.link_name")  # fmt: skip
    if link not in robot.frame_names:
        raise InputError(f"unknown link {link!r} (links: {', '.join(robot.frame_names)})", f"{pw}.link_name")
    T_link_tcp = fk.tcp_from(link)
    if T_link_tcp is None:
        raise InputError(f"{link!r} does not move rigidly with the TCP ({robot.tcp}), so its pose does not fix a TCP "
                         "pose; constrain the hand or the flange", f"{pw}.link_name")  # fmt: skip
    off = pc.get("target_point_offset")
    offset = np.zeros(3) if off is None else np.asarray(_vec_or_mapping(off, "xyz", f"{pw}.target_point_offset"))
    region = require_mapping(require_key(pc, "constraint_region", pw), f"{pw}.constraint_region")
    rw = f"{pw}.constraint_region"
    prims = _require_list(require_key(region, "primitives", rw), f"{rw}.primitives", nonempty=True)
    poses = _require_list(require_key(region, "primitive_poses", rw), f"{rw}.primitive_poses", nonempty=True)
    if len(prims) != 1 or len(poses) != 1:
        raise InputError(f"{len(prims)} primitives and {len(poses)} primitive_poses; elmp takes one region (a sphere "
                         "or a box around the target point)", f"{rw}.primitives")  # fmt: skip
    prim = require_mapping(prims[0], f"{rw}.primitives[0]")
    kind = prim.get("type")
    dims = [as_float(v, f"{rw}.primitives[0].dimensions[{i}]")
            for i, v in enumerate(_require_list(require_key(prim, "dimensions", f"{rw}.primitives[0]"),
                                                f"{rw}.primitives[0].dimensions"))]  # fmt: skip
    if kind in (2, "sphere") and len(dims) == 1:
        tol = dims[0]
    elif kind in (1, "box") and len(dims) == 3:
        tol = 0.5 * min(dims)
    else:
        raise InputError(f"a position region must be a sphere [radius] or a box [x, y, z], got type {kind!r} with "
                         f"{len(dims)} dimensions", f"{rw}.primitives[0]")  # fmt: skip
    pose_d = require_mapping(poses[0], f"{rw}.primitive_poses[0]")
    point = np.asarray(_vec_or_mapping(require_key(pose_d, "position", f"{rw}.primitive_poses[0]"), "xyz",
                                       f"{rw}.primitive_poses[0].position"))  # fmt: skip
    o = _vec_or_mapping(require_key(oc, "orientation", ow), "xyzw", f"{ow}.orientation")
    w, x, y, z = _quat_wxyz(o, f"{ow}.orientation", "xyzw")
    R_link = Pose((0.0, 0.0, 0.0), (w, x, y, z)).matrix[:3, :3]
    T_link = np.eye(4)
    T_link[:3, :3] = R_link
    T_link[:3, 3] = point - R_link @ offset  # the link's point `offset` lies at the region's centre
    tols = [as_float(oc.get(f"absolute_{a}_axis_tolerance", 0.0), f"{ow}.absolute_{a}_axis_tolerance") for a in "xyz"]
    asked = {"link": link, "target_point_offset": [float(v) for v in offset], "position_tolerance_m": float(tol),
             "orientation_tolerance_rad": [float(t) for t in tols]}  # fmt: skip
    return Pose.from_matrix(_clean(T_link @ T_link_tcp)), asked


def _goal(req: Mapping, robot, fk, fixed: set[str], clip_tol: float, clipped: list[str]):
    """-> (TCP target, goal configuration or None, number of goal constraints, what a pose goal asked)."""
    gcs = _require_list(require_key(req, "goal_constraints", ""), "goal_constraints", nonempty=True)
    gw = "goal_constraints[0]"
    gc = require_mapping(gcs[0], gw)
    if gc.get("joint_constraints"):
        goal = _goal_joints(gc, gw, robot, clip_tol, clipped)
        return fk.tcp_pose(goal), goal, len(gcs), None
    if gc.get("position_constraints") or gc.get("orientation_constraints"):
        target, asked = _goal_pose(gc, gw, robot, fk, fixed)
        return target, None, len(gcs), asked
    kinds = [k for k in ("visibility_constraints",) if gc.get(k)]
    why = f" (it has only {', '.join(kinds)})" if kinds else ""
    raise InputError(f"no joint_constraints and no position + orientation constraints{why}: elmp plans to a joint "
                     "configuration or a pose", f"{gw}.joint_constraints")  # fmt: skip


def import_moveit(
    scene_path,
    request_path,
    robot=None,
    problem_id=None,
    *,
    env: str = "external/moveit",
    clip_tol: float = DEFAULT_CLIP_TOL,
) -> Problem:
    """One problem from a MoveIt planning scene and a motion plan request (YAML files).

    ``problem_id`` defaults to the request file's stem; ``env`` must be ``external/<name>``.
    """
    robot = _robot(robot)
    if not env.startswith("external/") or env == "external/":
        raise InputError(f"an imported problem's env must be 'external/<name>', got {env!r}", "env")
    scene_src, req_src = str(scene_path), str(request_path)
    warnings: list[str] = []
    fk = _FK(robot)
    try:
        scene = _load_scene(scene_path)
        _check_robot_name(scene, "robot_model_name", robot, "")
        obstacles = _moveit_obstacles(scene, "", warnings)
        tool = _attached_tool(scene, robot, fk, warnings)
    except InputError as e:
        raise e.with_source(scene_src) from None
    clipped: list[str] = []
    try:
        req = require_mapping(_load_yaml(request_path), "")
        ss = req.get("start_state")
        js = ss.get("joint_state") if isinstance(ss, Mapping) else None
        has_start = isinstance(js, Mapping) and bool(js.get("name"))
        opening = _gripper_opening(js, "start_state.joint_state", robot, warnings)
        if has_start:
            start = _arm_joints(js, robot, "start_state.joint_state", clip_tol, clipped)
        target, goal, n_goals, asked = _goal(req, robot, fk, _identity_fixed_frames(scene), clip_tol, clipped)
    except InputError as e:
        raise e.with_source(req_src) from None
    if not has_start:
        try:
            rs = require_key(scene, "robot_state", "")
            js = require_key(require_mapping(rs, "robot_state"), "joint_state", "robot_state")
            start = _arm_joints(js, robot, "robot_state.joint_state", clip_tol, clipped)
        except InputError as e:
            raise InputError(
                f"the request has no start_state.joint_state and the scene's robot state cannot be used: {e.message}",
                e.field,
                scene_src,
            ) from None
    if opening is None:  # the request's start state is a diff on the scene's robot state
        rs = scene.get("robot_state")
        js_scene = rs.get("joint_state") if isinstance(rs, Mapping) else None
        try:
            opening = _gripper_opening(js_scene, "robot_state.joint_state", robot, warnings)
        except InputError as e:
            raise e.with_source(scene_src) from None
    try:
        allowed = _allowed_contacts(scene)
    except InputError as e:
        raise e.with_source(scene_src) from None
    extras: dict = {
        "source": {
            "format": "moveit",
            "scene_file": os.path.basename(scene_src),
            "request_file": os.path.basename(req_src),
        },
        "moveit": {k: req[k] for k in ("planner_id", "group_name", "allowed_planning_time") if k in req},
    }
    if scene.get("name"):
        extras["moveit"]["scene_name"] = scene["name"]
    if not has_start:
        extras["moveit"]["start_from"] = "scene robot_state"
    if n_goals > 1:
        extras["moveit"]["goal_constraints_ignored"] = n_goals - 1
    if asked is not None:
        extras["moveit"]["pose_goal"] = asked
    for key, name in (("max_velocity_scaling_factor", "velocity_scale"),
                      ("max_acceleration_scaling_factor", "acceleration_scale")):  # fmt: skip
        if req.get(key) is None:
            continue
        v = as_float(req[key], key)
        if v == 0.0:  # MoveIt's "unset": the full limits
            continue
        extras[name] = check_scale(v, key)
    if opening is not None:
        extras["gripper_opening"] = opening
    if allowed:
        extras["allowed_contacts"] = allowed
    if clipped:
        extras["clipped_to_limits"] = clipped
    if warnings:
        extras["import_warnings"] = warnings
    pid = problem_id if problem_id is not None else Path(req_src).stem
    if not isinstance(pid, str) or not pid:
        raise InputError(f"expected a non-empty problem id, got {pid!r}", "problem_id")
    return Problem(
        id=pid,
        env=env,
        scene=Scene(obstacles),
        tool=tool,
        start=start,
        target=target,
        hard=False,
        goal_configuration=goal,
        extras=extras,
    )


# ----------------------------------------------------------------------------- many files

_SCENE_RE = re.compile(r"^scene(?P<key>\d+)\.ya?ml$")
_REQUEST_RE = re.compile(r"^request(?P<key>\d+)\.ya?ml$")


def _moveit_folder_pairs(folder: Path) -> list[tuple[Path, Path, str]]:
    """MotionBenchMaker layout: ``sceneNNNN.yaml`` + ``requestNNNN.yaml`` (``scene_sensed*`` ignored)."""
    scenes, requests = {}, {}
    for f in sorted(folder.iterdir()):
        if m := _SCENE_RE.match(f.name):
            scenes[m["key"]] = f
        elif m := _REQUEST_RE.match(f.name):
            requests[m["key"]] = f
    if not scenes and not requests:
        raise InputError("no sceneNNNN.yaml / requestNNNN.yaml pairs in this folder", source=str(folder))
    lonely = sorted(set(scenes) ^ set(requests))
    if lonely:
        k = lonely[0]
        have, lack = ("scene", "request") if k in scenes else ("request", "scene")
        raise InputError(f"{have}{k}.yaml has no matching {lack}{k}.yaml", source=str(folder))
    return [(scenes[k], requests[k], k) for k in sorted(scenes, key=lambda s: (len(s), s))]


def import_problem_files(paths: list[str], fmt: str, robot=None, clip_tol: float = DEFAULT_CLIP_TOL) -> ProblemSet:
    """Import external problem files into one :class:`ProblemSet`.

    ``fmt="robometrics"``: each path is a robometrics YAML file, or a folder whose ``*.yaml`` /
    ``*.yml`` files are all robometrics files (read in name order).

    ``fmt="moveit"``: paths are read in order; a file is a planning scene and must be followed by
    its request file (``scene_a.yaml request_a.yaml scene_b.yaml request_b.yaml``; the problem id
    is the request file's stem, env ``external/moveit``); a folder contributes every
    ``sceneNNNN.yaml`` / ``requestNNNN.yaml`` pair in it (MotionBenchMaker's layout; id
    ``"{folder}-{NNNN}"``, env ``"external/{folder}"``).

    Problem ids must be unique across all files.
    """
    if fmt not in IMPORT_FORMATS:
        raise InputError(f"unknown import format {fmt!r}; expected one of {list(IMPORT_FORMATS)}", "format")
    if isinstance(paths, (str, os.PathLike)):
        paths = [paths]
    paths = [Path(p) for p in paths]
    if not paths:
        raise InputError("no files to import", "paths")
    robot = _robot(robot)
    problems: list[Problem] = []
    origin: dict[str, str] = {}  # id -> file it came from

    def add(p: Problem, src: str) -> None:
        if p.id in origin:
            raise InputError(f"duplicate problem id {p.id!r} (also in {origin[p.id]})", "id", src)
        origin[p.id] = src
        problems.append(p)

    if fmt == "robometrics":
        files: list[Path] = []
        for p in paths:
            if p.is_dir():
                found = sorted(f for f in p.iterdir() if f.suffix in (".yaml", ".yml") and f.is_file())
                if not found:
                    raise InputError("no .yaml files in this folder", source=str(p))
                files.extend(found)
            else:
                files.append(p)
        for f in files:
            for prob in import_robometrics(f, robot, clip_tol=clip_tol):
                add(prob, str(f))
    else:
        i = 0
        while i < len(paths):
            p = paths[i]
            if p.is_dir():
                name = p.resolve().name
                for scene_f, req_f, key in _moveit_folder_pairs(p):
                    add(
                        import_moveit(
                            scene_f, req_f, robot, f"{name}-{key}", env=f"external/{name}", clip_tol=clip_tol
                        ),
                        str(req_f),
                    )
                i += 1
                continue
            if i + 1 >= len(paths) or paths[i + 1].is_dir():
                raise InputError("a MoveIt scene file must be followed by its request file", "paths", str(p))
            add(import_moveit(p, paths[i + 1], robot, clip_tol=clip_tol), str(paths[i + 1]))
            i += 2
    extras = {"imported_from": {"format": fmt, "files": [str(p) for p in paths]}}
    return ProblemSet(problems, robot.name, extras)


# ----------------------------------------------------------------------------- validity

#: the planners' env margin (m) under which :func:`check_imported` reports the sphere-model verdict
PLANNER_ENV_MARGIN = 0.01


def _mesh_reason(rep) -> str:
    kinds = [k for k, hit in (("env", rep.env), ("self", rep.self)) if hit]
    return "ok" if not kinds else "+".join(kinds) + "_collision"


@dataclass(frozen=True)
class ImportCheck:
    """The verdict on one imported problem.

    ``start`` / ``goal``: the mesh checker's verdict (``"ok"``, ``"env_collision"``,
    ``"self_collision"``, ``"env+self_collision"``; ``goal`` is ``"no_goal_configuration"`` when the
    problem has none); ``*_bodies``: the colliding ``(body, obstacle name)`` / ``(body, body)`` pairs.
    ``planner_start`` / ``planner_goal``: whether the planners' sphere model accepts the state at
    ``planner_margin`` (None without a goal configuration)."""

    problem_id: str
    start: str
    goal: str
    planner_start: bool
    planner_goal: bool | None
    planner_margin: float = PLANNER_ENV_MARGIN
    start_pairs: tuple = ()
    goal_pairs: tuple = ()

    @property
    def valid(self) -> bool:
        return self.start == "ok" and self.goal in ("ok", "no_goal_configuration")

    @property
    def reason(self) -> str:
        """``"ok"`` or the first reason the problem is rejected: ``start_<kind>`` / ``goal_<kind>``."""
        if self.start != "ok":
            return f"start_{self.start}"
        if not self.valid:
            return f"goal_{self.goal}"
        return "ok"

    def to_dict(self) -> dict:
        return {
            "valid": self.valid,
            "reason": self.reason,
            "start": self.start,
            "goal": self.goal,
            "start_pairs": [list(p) for p in self.start_pairs],
            "goal_pairs": [list(p) for p in self.goal_pairs],
            "planner_start_valid": self.planner_start,
            "planner_goal_valid": self.planner_goal,
            "planner_env_margin": self.planner_margin,
        }


def check_imported(
    problems, robot=None, planner_margin: float = PLANNER_ENV_MARGIN, checker=None, record: bool = True
) -> list[ImportCheck]:
    """Judge the start and goal configuration of each problem (see the module docstring).

    Parameters
    ----------
    problems : sequence of Problem or ProblemSet
    robot : RobotDescription or str, optional
    planner_margin : float
        Env margin (m, >= 0) of the sphere-model verdict (the OMPL planners use 0.01).
    checker : MeshCollisionChecker, optional
        Default: the shared one.
    record : bool
        Also store each verdict (:meth:`ImportCheck.to_dict`) in ``problem.extras["import_check"]``.

    Returns
    -------
    list of ImportCheck, one per problem, in order.
    """
    from elmp.robot.mesh_checker import mesh_checker
    from elmp.robot.sphere_checker import SphereChecker

    margin = as_float(planner_margin, "planner_margin")
    if not margin >= 0.0:
        raise InputError(f"must be >= 0, got {planner_margin!r}", "planner_margin")
    robot = _robot(robot)
    checker = checker or mesh_checker(robot)
    problems = list(problems.problems if isinstance(problems, ProblemSet) else problems)
    out = []
    for p in problems:
        names = [o.name or f"obstacle[{k}]" for k, o in enumerate(p.scene.obstacles) if not o.is_padding]
        qs = [p.start] + ([] if p.goal_configuration is None else [p.goal_configuration])
        reps = checker.check_many(np.asarray(qs, dtype=np.float64), p.scene, p.tool)

        def pairs(rep, names=names):
            return tuple((b, names[o]) for b, o in rep.env_pairs) + tuple(tuple(bb) for bb in rep.self_pairs)

        sc = SphereChecker(p.scene, p.tool, robot, env_margin=margin)
        has_goal = p.goal_configuration is not None
        c = ImportCheck(
            problem_id=p.id,
            start=_mesh_reason(reps[0]),
            goal=_mesh_reason(reps[1]) if has_goal else "no_goal_configuration",
            planner_start=bool(sc.valid(p.start)),
            planner_goal=bool(sc.valid(p.goal_configuration)) if has_goal else None,
            planner_margin=margin,
            start_pairs=pairs(reps[0]),
            goal_pairs=pairs(reps[1]) if has_goal else (),
        )
        if record:
            p.extras["import_check"] = c.to_dict()
        out.append(c)
    return out


def summarize_checks(checks: Sequence[ImportCheck]) -> dict:
    """Counts over :func:`check_imported` verdicts: ``n``, ``valid``, ``rejected``, ``reasons``
    (rejection reason -> count), ``planner_start_valid``, ``planner_goal_valid`` and
    ``planner_valid`` (valid, and both states accepted by the sphere model)."""
    from collections import Counter

    reasons = Counter(c.reason for c in checks if not c.valid)
    return {
        "n": len(checks),
        "valid": sum(c.valid for c in checks),
        "rejected": sum(not c.valid for c in checks),
        "reasons": dict(reasons.most_common()),
        "planner_env_margin": checks[0].planner_margin if checks else PLANNER_ENV_MARGIN,
        "planner_start_valid": sum(c.planner_start for c in checks),
        "planner_goal_valid": sum(bool(c.planner_goal) for c in checks),
        "planner_valid": sum(c.valid and c.planner_start and c.planner_goal is not False for c in checks),
    }


__all__ = [
    "BASE_FRAMES",
    "IMPORT_FORMATS",
    "PLANNER_ENV_MARGIN",
    "ImportCheck",
    "check_imported",
    "import_moveit",
    "import_problem_files",
    "import_robometrics",
    "summarize_checks",
]
