"""Robot descriptions: a serial URDF arm compiled into a flat list of frames.

A :class:`RobotDescription` holds everything the maths needs and nothing of learning: the frame
tree in topological order (parent index, fixed origin, joint type/axis, which actuated joint
drives it), joint limits, named frames (flange, TCP), collision meshes per link, fixed values
of non-actuated joints (the Panda's fingers) and the links a held tool may touch.

A robot is data: a URDF plus a small description file (``robots/panda.yaml``,
``robots/iiwa7.yaml``, or a user's own; :func:`load_robot`) naming its joints, limits, flange and
TCP, fixed joints, the links a held tool may touch, its gripper and its IK. :func:`panda` is the
default robot.
"""

from __future__ import annotations

import contextlib
import contextvars
import os
from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np

from elmp.errors import InputError
from elmp.geometry.transforms import rpy_to_matrix_np

FIXED, REVOLUTE, PRISMATIC = 0, 1, 2
_JOINT_TYPES = {"fixed": FIXED, "revolute": REVOLUTE, "continuous": REVOLUTE, "prismatic": PRISMATIC}


@dataclass(frozen=True)
class CollisionMesh:
    path: str
    T_link_mesh: np.ndarray  # (4,4)
    scale: tuple[float, float, float] = (1.0, 1.0, 1.0)


@dataclass(frozen=True, eq=False)
class RobotDescription:
    """A serial arm compiled to frames. Frame ``i`` has pose ``T_world_i = T_world_parent[i] @
    origin[i] @ J_i(q)``; ``J_i`` is a rotation/translation along ``axis[i]`` by
    ``q[joint_index[i]]`` (actuated), by ``fixed_value[i]`` (a joint held fixed), or identity."""

    name: str
    urdf_path: str
    frame_names: tuple[str, ...]
    parent: tuple[int, ...]  # -1 for the root
    origin: np.ndarray  # (F,4,4)
    joint_type: tuple[int, ...]
    axis: np.ndarray  # (F,3)
    joint_index: tuple[int, ...]  # actuated joint driving the frame, or -1
    fixed_value: tuple[float, ...]  # value of a non-actuated movable joint (e.g. fingers)
    joint_names: tuple[str, ...]
    lower: np.ndarray  # (dof,)
    upper: np.ndarray
    velocity_limits: np.ndarray
    neutral: np.ndarray
    flange: str
    tcp: str
    collision_meshes: dict = field(default_factory=dict)  # link name -> list[CollisionMesh]
    tool_allowed_links: tuple[str, ...] = ()
    gripper_links: tuple[str, ...] = ()  # the end effector drawn / sampled at the target (hand, fingers)
    acceleration_limits: np.ndarray | None = None  # (dof,) rad/s², the datasheet's
    jerk_limits: np.ndarray | None = None  # (dof,) rad/s³
    #: the robot's analytic IK, a name in :data:`elmp.robot.ik.ANALYTIC_IK` ("frankik" for the
    #: Panda), parametrised by the value of joint ``ik_free_joint``; None: numerical IK only
    analytic_ik: str | None = None
    ik_free_joint: int | None = None
    #: frames whose fixed joint value is the gripper's opening (m per finger; the Panda's two
    #: fingers), which a problem may set (``gripper_opening``), and that joint's URDF range
    gripper_frames: tuple[str, ...] = ()
    gripper_range: tuple[float, float] | None = None
    #: how :func:`get_robot` finds it again (in a worker process, from a file): a name of
    #: :data:`ROBOTS` or the path of its description file (None: built in code)
    source: str | None = None

    @property
    def gripper_opening(self) -> float | None:
        """The opening the gripper frames stand at (None: the robot has no gripper joints)."""
        if not self.gripper_frames:
            return None
        return float(self.fixed_value[self.frame_index(self.gripper_frames[0])])

    @property
    def dof(self) -> int:
        return len(self.joint_names)

    def frame_index(self, name: str) -> int:
        try:
            return self.frame_names.index(name)
        except ValueError:
            raise KeyError(f"robot {self.name!r} has no frame {name!r}; frames: {self.frame_names}") from None

    @property
    def collision_links(self) -> tuple[str, ...]:
        """Links with collision geometry, in frame order."""
        return tuple(n for n in self.frame_names if n in self.collision_meshes)

    @property
    def static_links(self) -> tuple[str, ...]:
        """Collision links whose pose no actuated joint changes (the fixed base, e.g. ``panda_link0``,
        and anything rigidly attached to it). Their contact with the scene is the same at every
        configuration -- it describes how the robot is mounted, not a motion -- so the collision
        checkers leave them out of *environment* checks (they still count for self-collision)."""
        out = []
        for name in self.collision_links:
            i = self.frame_index(name)
            while i >= 0 and self.joint_index[i] < 0:
                i = self.parent[i]
            if i < 0:
                out.append(name)
        return tuple(out)

    def adjacent(self, a: str, b: str) -> bool:
        """True when two collision links are neighbours: one is the other's nearest ancestor
        with geometry (frames without geometry, such as the flange, are looked through)."""
        return self._geometric_parent(a) == b or self._geometric_parent(b) == a

    def _geometric_parent(self, name: str) -> str | None:
        i = self.parent[self.frame_index(name)]
        while i >= 0:
            if self.frame_names[i] in self.collision_meshes:
                return self.frame_names[i]
            i = self.parent[i]
        return None

    def check_within_limits(self, q, where: str = "q", tol: float = 1e-6) -> None:
        """Raise :class:`InputError` naming the first joint outside its limits (or not finite)."""
        q = np.asarray(q, dtype=np.float64)
        if q.shape[-1] != self.dof:
            raise InputError(f"expected {self.dof} joint values, got {q.shape[-1]}", where)
        for i in range(self.dof):
            v = q[..., i]
            if not np.all(np.isfinite(v)):
                raise InputError(f"joint {self.joint_names[i]} is not finite", f"{where}[{i}]")
            if np.any(v < self.lower[i] - tol) or np.any(v > self.upper[i] + tol):
                bad = float(np.ravel(v)[np.argmax(np.ravel((v < self.lower[i] - tol) | (v > self.upper[i] + tol)))])
                raise InputError(
                    f"joint {self.joint_names[i]} = {bad:.4f} outside limits "
                    f"[{self.lower[i]:.4f}, {self.upper[i]:.4f}]",
                    f"{where}[{i}]",
                )

    def within_limits(self, q, tol: float = 1e-6) -> np.ndarray:
        q = np.asarray(q)
        return np.all((q >= self.lower - tol) & (q <= self.upper + tol), axis=-1)


def _silence_urdf_parser() -> None:
    from pytorch_kinematics.urdf_parser_py.xml_reflection import core

    core.on_error = lambda message: None


#: bump when the parse's output changes: cached parses of older versions are not read
URDF_PARSE_VERSION = 1


def _parsed_urdf(urdf_path: str, joint_names: list[str], fixed_joint_values: dict[str, float],
                 package_dir: str) -> dict:  # fmt: skip
    """The frame tree of a URDF as plain lists (JSON), from the cache when this very file (by
    content) was parsed with the same arguments before: parsing costs the URDF parser's import
    (~1 s) and the parse, on every process start."""
    from elmp.cache import cache_dir, digest, load_json, save_json

    with open(urdf_path, "rb") as f:
        raw = f.read()
    key = digest(URDF_PARSE_VERSION, raw, os.path.abspath(urdf_path), joint_names, fixed_joint_values, package_dir)
    path = os.path.join(cache_dir("urdf"), f"{key}.json")
    d = load_json(path)
    if d is None:
        d = _parse_urdf(raw.decode("utf-8"), urdf_path, joint_names, fixed_joint_values, package_dir)
        save_json(path, d)
    return d


def _parse_urdf(text: str, urdf_path: str, joint_names: list[str], fixed_joint_values: dict[str, float],
                package_dir: str) -> dict:  # fmt: skip
    from pytorch_kinematics.urdf_parser_py.urdf import URDF

    _silence_urdf_parser()
    urdf = URDF.from_xml_string(text)

    children: dict[str, list] = {}
    child_links = set()
    for j in urdf.joints:
        children.setdefault(j.parent, []).append(j)
        child_links.add(j.child)
    roots = [link.name for link in urdf.links if link.name not in child_links]
    if len(roots) != 1:
        raise InputError(f"URDF must have exactly one root link, found {roots}", "robot", urdf_path)

    names, parent, origin, jtype, axis, jidx, fval = [], [], [], [], [], [], []

    def add(frame, par, T, jt, ax, ji, fv):
        names.append(frame)
        parent.append(par)
        origin.append(T)
        jtype.append(jt)
        axis.append(ax)
        jidx.append(ji)
        fval.append(fv)

    add(roots[0], -1, np.eye(4), FIXED, np.zeros(3), -1, 0.0)
    stack = [roots[0]]
    while stack:  # depth-first keeps each chain contiguous
        link = stack.pop()
        pi = names.index(link)
        for j in sorted(children.get(link, []), key=lambda j: j.name, reverse=True):
            T = np.eye(4)
            if j.origin is not None:
                T[:3, :3] = rpy_to_matrix_np(*(j.origin.rpy or [0, 0, 0]))
                T[:3, 3] = j.origin.xyz or [0, 0, 0]
            jt = _JOINT_TYPES.get(j.type)
            if jt is None:
                raise InputError(f"unsupported joint type {j.type!r} of joint {j.name}", "robot", urdf_path)
            ax = np.asarray(j.axis if j.axis is not None else [1.0, 0.0, 0.0], dtype=np.float64)
            ji, fv = -1, 0.0
            if jt != FIXED:
                if j.name in joint_names:
                    ji = joint_names.index(j.name)
                elif j.name in fixed_joint_values:
                    fv = float(fixed_joint_values[j.name])
                else:
                    raise InputError(
                        f"movable joint {j.name} is neither actuated nor given a fixed value", "robot", urdf_path
                    )
            add(j.child, pi, T, jt, ax / max(np.linalg.norm(ax), 1e-12), ji, fv)
            stack.append(j.child)
    missing = [n for n in joint_names if n not in [j.name for j in urdf.joints]]
    if missing:
        raise InputError(f"URDF has no joints {missing}", "robot.joint_names", urdf_path)

    meshes: dict[str, list] = {}
    for link in urdf.links:
        for c in link.collisions:
            g = c.geometry
            if not hasattr(g, "filename"):
                continue
            path = g.filename
            if path.startswith("package://"):
                path = os.path.join(package_dir, path[len("package://") :])
            elif not os.path.isabs(path):
                path = os.path.join(os.path.dirname(urdf_path), path)
            T = np.eye(4)
            if c.origin is not None:
                T[:3, :3] = rpy_to_matrix_np(*(c.origin.rpy or [0, 0, 0]))
                T[:3, 3] = c.origin.xyz or [0, 0, 0]
            scale = tuple(g.scale) if getattr(g, "scale", None) else (1.0, 1.0, 1.0)
            meshes.setdefault(link.name, []).append([path, T.tolist(), list(scale)])

    return {"names": names, "parent": parent, "origin": [T.tolist() for T in origin], "jtype": jtype,
            "axis": [a.tolist() for a in axis], "jidx": jidx, "fval": fval, "meshes": meshes}  # fmt: skip


def from_urdf(
    urdf_path: str,
    *,
    name: str,
    joint_names: list[str],
    lower,
    upper,
    velocity_limits,
    neutral,
    flange: str,
    tcp_parent: str,
    tcp_offset: np.ndarray,
    tcp_name: str = "tcp",
    fixed_joint_values: dict[str, float] | None = None,
    tool_allowed_links: tuple[str, ...] = (),
    gripper_links: tuple[str, ...] = (),
    acceleration_limits=None,
    jerk_limits=None,
    package_dir: str | None = None,
    analytic_ik: str | None = None,
    ik_free_joint: int | None = None,
    gripper_frames: tuple[str, ...] = (),
    gripper_range: tuple[float, float] | None = None,
) -> RobotDescription:
    """Compile a serial URDF (with fixed branches, e.g. fingers) into a RobotDescription.

    ``joint_names`` are the actuated joints in q order; any other movable joint must appear in
    ``fixed_joint_values`` (mimic joints included). ``tcp_offset`` (4,4) is T_parent_tcp.
    ``package://`` mesh paths resolve against ``package_dir`` (default: the URDF's folder).
    """
    package_dir = package_dir or os.path.dirname(urdf_path)
    fixed_joint_values = {k: float(v) for k, v in (fixed_joint_values or {}).items()}
    d = _parsed_urdf(urdf_path, list(joint_names), fixed_joint_values, package_dir)
    names, parent, jtype, jidx, fval = d["names"], d["parent"], d["jtype"], d["jidx"], d["fval"]
    origin = [np.asarray(T, dtype=np.float64) for T in d["origin"]]
    axis = [np.asarray(a, dtype=np.float64) for a in d["axis"]]
    if tcp_parent not in names:
        raise InputError(f"URDF has no link {tcp_parent!r} (the TCP's parent)", "robot.tcp_parent", urdf_path)
    names, parent, jtype, jidx, fval = list(names), list(parent), list(jtype), list(jidx), list(fval)
    names.append(tcp_name)
    parent.append(names.index(tcp_parent))
    origin.append(np.asarray(tcp_offset, dtype=np.float64))
    jtype.append(FIXED)
    axis.append(np.zeros(3))
    jidx.append(-1)
    fval.append(0.0)
    meshes = {link: [CollisionMesh(path, np.asarray(T, dtype=np.float64), tuple(scale)) for path, T, scale in parts]
              for link, parts in d["meshes"].items()}  # fmt: skip

    origin_arr = np.stack(origin)
    axis_arr = np.stack(axis)
    origin_arr.setflags(write=False)  # shared by every model built from it
    axis_arr.setflags(write=False)
    return RobotDescription(
        name=name,
        urdf_path=urdf_path,
        frame_names=tuple(names),
        parent=tuple(parent),
        origin=origin_arr,
        joint_type=tuple(jtype),
        axis=axis_arr,
        joint_index=tuple(jidx),
        fixed_value=tuple(fval),
        joint_names=tuple(joint_names),
        lower=np.asarray(lower, dtype=np.float64),
        upper=np.asarray(upper, dtype=np.float64),
        velocity_limits=np.asarray(velocity_limits, dtype=np.float64),
        neutral=np.asarray(neutral, dtype=np.float64),
        flange=flange,
        tcp=tcp_name,
        collision_meshes=meshes,
        tool_allowed_links=tuple(tool_allowed_links),
        gripper_links=tuple(gripper_links),
        acceleration_limits=None if acceleration_limits is None else np.asarray(acceleration_limits, dtype=np.float64),
        jerk_limits=None if jerk_limits is None else np.asarray(jerk_limits, dtype=np.float64),
        analytic_ik=analytic_ik,
        ik_free_joint=ik_free_joint,
        gripper_frames=tuple(gripper_frames),
        gripper_range=None if gripper_range is None else (float(gripper_range[0]), float(gripper_range[1])),
    )


# ----------------------------------------------------------------------------- robots as data
#: the robots that ship with elmp: one description file each (``robots/<name>.yaml``)
ROBOTS_DIR = os.path.join(os.path.dirname(os.path.abspath(__file__)), "robots")
_REQUIRED = ("name", "urdf", "joints", "lower", "upper", "velocity", "neutral", "flange", "tcp")
_OPTIONAL = ("acceleration", "jerk", "fixed_joints", "tool_allowed_links", "gripper_links", "gripper", "ik")


def _read_description(path: str) -> dict:
    """A robot description file's mapping, every key checked (InputError naming the field)."""
    import yaml

    from elmp.files import read_text

    try:
        d = yaml.safe_load(read_text(path, "robot description file"))
    except yaml.YAMLError as e:
        raise InputError(f"not valid YAML: {str(e).splitlines()[0]}", "robot", path) from None
    if not isinstance(d, dict):
        raise InputError("expected a mapping of robot fields", "robot", path)
    unknown = sorted(set(d) - set(_REQUIRED) - set(_OPTIONAL))
    if unknown:
        raise InputError(f"unknown fields {unknown}; known: {list(_REQUIRED + _OPTIONAL)}", "robot", path)
    for k in _REQUIRED:
        if k not in d:
            raise InputError("missing", f"robot.{k}", path)
    n = len(d["joints"]) if isinstance(d["joints"], list) else 0
    if not n or not all(isinstance(j, str) for j in d["joints"]):
        raise InputError("expected a list of joint names", "robot.joints", path)
    for k in ("lower", "upper", "velocity", "neutral", "acceleration", "jerk"):
        v = d.get(k)
        if v is None:
            continue
        a = np.asarray(v, dtype=np.float64) if isinstance(v, list) and all(
            isinstance(x, (int, float)) and not isinstance(x, bool) for x in v) else None  # fmt: skip
        if a is None or a.shape != (n,) or not np.isfinite(a).all():
            raise InputError(f"expected {n} numbers (one per joint), got {v!r:.80}", f"robot.{k}", path)
        if k in ("velocity", "acceleration", "jerk") and not (a > 0).all():
            raise InputError("every limit must be positive", f"robot.{k}", path)
    if not (np.asarray(d["lower"]) < np.asarray(d["upper"])).all():
        raise InputError("every lower limit must be below its upper limit", "robot.lower", path)
    if len(set(d["joints"])) != n:
        raise InputError("a joint is named twice", "robot.joints", path)

    def numbers(v, k: int) -> bool:
        return isinstance(v, list) and len(v) == k and all(
            isinstance(x, (int, float)) and not isinstance(x, bool) and np.isfinite(x) for x in v)  # fmt: skip

    def names(v) -> bool:
        return isinstance(v, list) and all(isinstance(x, str) and x for x in v)

    tcp = d["tcp"]
    if not isinstance(tcp, dict) or not isinstance(tcp.get("parent"), str) or set(tcp) - {"parent", "xyz", "rpy"}:
        raise InputError("expected {parent: LINK, xyz: [x, y, z], rpy: [r, p, y]} (xyz, rpy optional)", "robot.tcp",
                         path)  # fmt: skip
    for k in ("xyz", "rpy"):
        if k in tcp and not numbers(tcp[k], 3):
            raise InputError(f"expected 3 numbers, got {tcp[k]!r:.60}", f"robot.tcp.{k}", path)
    for k in ("name", "urdf", "flange"):
        if not isinstance(d[k], str) or not d[k]:
            raise InputError(f"expected a name, got {d[k]!r:.60}", f"robot.{k}", path)
    for k in ("tool_allowed_links", "gripper_links"):
        if d.get(k) is not None and not names(d[k]):
            raise InputError(f"expected a list of link names, got {d[k]!r:.60}", f"robot.{k}", path)
    fixed = d.get("fixed_joints")
    if fixed is not None and not (isinstance(fixed, dict) and all(
            isinstance(k, str) and numbers([v], 1) for k, v in fixed.items())):  # fmt: skip
        raise InputError(f"expected {{joint: value}}, got {fixed!r:.60}", "robot.fixed_joints", path)
    for k, keys in (("gripper", {"frames", "range"}), ("ik", {"analytic", "free_joint"})):
        v = d.get(k)
        if v is not None and (not isinstance(v, dict) or set(v) - keys):
            raise InputError(f"expected a mapping of {sorted(keys)}, got {v!r:.60}", f"robot.{k}", path)
    g = d.get("gripper") or {}
    if g.get("frames") is not None and not names(g["frames"]):
        raise InputError(f"expected a list of frame names, got {g['frames']!r:.60}", "robot.gripper.frames", path)
    if g.get("range") is not None and not (numbers(g["range"], 2) and g["range"][0] <= g["range"][1]):
        raise InputError(f"expected [low, high], got {g['range']!r:.60}", "robot.gripper.range", path)
    ik = d.get("ik") or {}
    if ik.get("analytic") is not None and not isinstance(ik["analytic"], str):
        raise InputError(f"expected a solver's name, got {ik['analytic']!r:.60}", "robot.ik.analytic", path)
    j = ik.get("free_joint")
    if j is not None and (isinstance(j, bool) or not isinstance(j, int) or not 0 <= j < n):
        raise InputError(f"expected a joint index in [0, {n}), got {j!r}", "robot.ik.free_joint", path)
    return d


def _urdf_path(spec: str, base: str) -> str:
    """``pybullet_data/<path>`` (the files that ship with pybullet), an absolute path, or a path
    relative to the description file's folder ``base``."""
    if spec.startswith("pybullet_data/"):
        import pybullet_data

        return os.path.join(pybullet_data.getDataPath(), spec[len("pybullet_data/") :])
    return spec if os.path.isabs(spec) else os.path.join(base, spec)


@lru_cache(maxsize=16)
def load_robot(path: str) -> RobotDescription:
    """The robot of a description file: a URDF plus its joints in q order, limits, neutral
    configuration, flange and TCP, the joints held fixed (and their values), the links a held tool
    may touch, the gripper's links and opening joints, and its IK (an analytic solver's name of
    :data:`elmp.robot.ik.ANALYTIC_IK`, else numerical). Spheres, hulls and surface samples are
    fitted from its meshes on first use and cached (:mod:`elmp.cache`)."""
    d = _read_description(path)
    T_tcp = np.eye(4)
    if any(d["tcp"].get("rpy") or ()):  # (exactly the identity otherwise: the cache keys hash the origins)
        T_tcp[:3, :3] = rpy_to_matrix_np(*(float(x) for x in d["tcp"]["rpy"]))
    T_tcp[:3, 3] = np.asarray(d["tcp"].get("xyz", [0.0, 0.0, 0.0]), dtype=np.float64)
    urdf = _urdf_path(str(d["urdf"]), os.path.dirname(os.path.abspath(path)))
    if not os.path.isfile(urdf):
        raise InputError(f"no URDF at {urdf}", "robot.urdf", path)
    gripper, ik = d.get("gripper") or {}, d.get("ik") or {}
    builtin = next((k for k, v in ROBOTS.items() if os.path.abspath(v) == os.path.abspath(path)), None)
    robot = from_urdf(
        urdf,
        name=str(d["name"]),
        joint_names=list(d["joints"]),
        lower=d["lower"],
        upper=d["upper"],
        velocity_limits=d["velocity"],
        neutral=d["neutral"],
        flange=str(d["flange"]),
        tcp_parent=d["tcp"]["parent"],
        tcp_offset=T_tcp,
        fixed_joint_values=d.get("fixed_joints") or {},
        tool_allowed_links=tuple(d.get("tool_allowed_links") or ()),
        gripper_links=tuple(d.get("gripper_links") or ()),
        acceleration_limits=d.get("acceleration"),
        jerk_limits=d.get("jerk"),
        analytic_ik=ik.get("analytic"),
        ik_free_joint=ik.get("free_joint"),
        gripper_frames=tuple(gripper.get("frames") or ()),
        gripper_range=tuple(gripper["range"]) if gripper.get("range") else None,
    )
    named = {"flange": [robot.flange], "tool_allowed_links": robot.tool_allowed_links,
             "gripper_links": robot.gripper_links, "gripper.frames": robot.gripper_frames}  # fmt: skip
    for field_, frames in named.items():
        missing = [f for f in frames if f not in robot.frame_names]
        if missing:
            raise InputError(f"the URDF has no link {missing[0]!r}", f"robot.{field_}", path)
    import dataclasses

    return dataclasses.replace(robot, source=builtin or os.path.abspath(path))


def robot_ref(robot: RobotDescription | None = None) -> str:
    """What a spawn worker passes to :func:`get_robot` to rebuild ``robot`` (default: the default
    robot): its name or description file, the base robot for a gripper variant."""
    robot = robot or default_robot()
    if robot.source is None:
        raise InputError(f"robot {robot.name!r} was built in code, not from a description file", "robot")
    return robot.source


#: name -> description file of the robots that ship with elmp (``elmp robots`` lists them)
ROBOTS = {f[:-5]: os.path.join(ROBOTS_DIR, f) for f in sorted(os.listdir(ROBOTS_DIR)) if f.endswith(".yaml")}

_PANDA = _read_description(ROBOTS["panda"])
PANDA_LOWER = np.asarray(_PANDA["lower"], dtype=np.float64)
PANDA_UPPER = np.asarray(_PANDA["upper"], dtype=np.float64)
PANDA_VELOCITY = np.asarray(_PANDA["velocity"], dtype=np.float64)
PANDA_ACCELERATION = np.asarray(_PANDA["acceleration"], dtype=np.float64)
PANDA_JERK = np.asarray(_PANDA["jerk"], dtype=np.float64)
PANDA_NEUTRAL = np.asarray(_PANDA["neutral"], dtype=np.float64)
PANDA_TCP_OFFSET = float(_PANDA["tcp"]["xyz"][2])  # m along panda_hand z
PANDA_FINGER_OPENING = float(_PANDA["gripper"]["range"][1])  # m per finger, fully open


def panda_urdf_path() -> str:
    return _urdf_path(_PANDA["urdf"], ROBOTS_DIR)


def panda() -> RobotDescription:
    """The Franka Panda with its hand, fingers fixed fully open, TCP = panda_hand + 0.1034 m z."""
    return load_robot(ROBOTS["panda"])


def get_robot(name: str = "panda") -> RobotDescription:
    """A robot by name (:data:`ROBOTS`) or by the path of its description file."""
    if name in ROBOTS:
        return load_robot(ROBOTS[name])
    if isinstance(name, str) and name.endswith((".yaml", ".yml")) and os.path.isfile(name):
        return load_robot(os.path.abspath(name))
    raise InputError(f"unknown robot {name!r}; known: {sorted(ROBOTS)}, or a robot description file (.yaml)", "robot")


_DEFAULT: contextvars.ContextVar[RobotDescription | None] = contextvars.ContextVar("elmp_robot", default=None)


def default_robot() -> RobotDescription:
    """The robot every function given ``robot=None`` uses: the one place a default robot is
    chosen. The Panda unless :func:`use_robot` says otherwise (in this context)."""
    r = _DEFAULT.get()
    return panda() if r is None else r


@contextlib.contextmanager
def use_robot(robot: RobotDescription | str | None):
    """Within the block, ``robot`` (a description, a name of :data:`ROBOTS` or a description
    file) is the default robot of every model, checker, sampler and planner built without one;
    None leaves the default as it is."""
    r = get_robot(robot) if isinstance(robot, str) else robot if robot is not None else default_robot()
    token = _DEFAULT.set(r)
    try:
        yield r
    finally:
        _DEFAULT.reset(token)


def gripper_variant(robot: RobotDescription, opening: float) -> RobotDescription:
    """``robot`` with its gripper joints (``robot.gripper_frames``: frames whose fixed value is the
    opening, e.g. the Panda's two fingers) at ``opening`` (m per finger); ``robot`` itself when it
    already stands there. One description per (robot, opening), so its checkers are built once."""
    if not robot.gripper_frames:
        raise InputError(f"robot {robot.name!r} has no gripper joints to set", "gripper_opening")
    idx = [robot.frame_index(f) for f in robot.gripper_frames]
    if all(robot.fixed_value[i] == opening for i in idx):
        return robot
    key = (id(robot), float(opening))
    if key not in _VARIANTS:
        import dataclasses

        fv = list(robot.fixed_value)
        for i in idx:
            fv[i] = float(opening)
        _VARIANTS[key] = (robot, dataclasses.replace(robot, fixed_value=tuple(fv)))
    return _VARIANTS[key][1]


_VARIANTS: dict = {}  # (id of the robot, opening) -> (the robot, kept alive; its variant)


def robot_for(problem, robot: RobotDescription | None = None) -> RobotDescription:
    """The robot that plans and judges ``problem``: ``robot`` (default :func:`default_robot`)
    with its gripper at the problem's ``gripper_opening`` where it gives one."""
    robot = robot or default_robot()
    g = problem.extras.get("gripper_opening") if problem is not None else None
    return robot if g is None else gripper_variant(robot, float(g))
