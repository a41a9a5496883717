"""A pybullet world with the robot's URDF: an independent cross-check of the mesh checker
(signed distances between pybullet's collision shapes), and the world the deploy camera renders
(:class:`elmp.deploy.camera.SimWorld` subclasses :class:`BulletWorld`)."""

from __future__ import annotations

import numpy as np

from elmp.errors import InputError
from elmp.verification.collision import as_configurations


class BulletWorld:
    """A pybullet DIRECT world with the robot's URDF, for cross-checking the mesh checker.

    Obstacles and tool primitives are pybullet primitive shapes (box, cylinder, sphere) at their
    exact poses; links are the URDF's collision meshes (pybullet uses their convex hulls). Self
    collision uses the mesh checker's pair list (so that pair *policy* does not show up as a
    geometric disagreement): its link pairs, and every tool primitive against the links the tool
    may not touch. Non-actuated joints (the fingers) are held at the description's values. The
    fixed base (``static_links``) is left out of env distances, as in the mesh checker.
    """

    def __init__(self, robot=None, self_pairs=None, tool_links=None):
        import pybullet as pb

        from elmp.robot.description import FIXED, default_robot
        from elmp.robot.mesh_checker import mesh_checker

        self.pb = pb
        self.robot = robot or default_robot()
        self.cid = pb.connect(pb.DIRECT)
        self.body = pb.loadURDF(self.robot.urdf_path, useFixedBase=True, physicsClientId=self.cid)
        base = pb.getBodyInfo(self.body, physicsClientId=self.cid)[0].decode()
        child = {}  # link name -> pybullet joint (= link) index
        joint = {}  # joint name -> index
        for j in range(pb.getNumJoints(self.body, physicsClientId=self.cid)):
            info = pb.getJointInfo(self.body, j, physicsClientId=self.cid)
            joint[info[1].decode()] = j
            child[info[12].decode()] = j
        child[base] = -1
        self._child = child
        missing = [n for n in self.robot.joint_names if n not in joint]
        if missing:
            raise InputError(f"joints {missing} are not in the URDF {self.robot.urdf_path}", "robot.joint_names")
        self.q_joints = [joint[n] for n in self.robot.joint_names]
        self.held = [
            (child[name], float(v))
            for name, jt, ji, v in zip(
                self.robot.frame_names, self.robot.joint_type, self.robot.joint_index, self.robot.fixed_value
            )
            if jt != FIXED and ji < 0 and name in child
        ]
        if self_pairs is None or tool_links is None:
            mc = mesh_checker(self.robot)
            self_pairs = [(mc.links[a], mc.links[b]) for a, b in mc.self_pairs] if self_pairs is None else self_pairs
            tool_links = [mc.links[i] for i in mc.tool_links] if tool_links is None else tool_links
        self.self_pairs = [(child[a], child[b]) for a, b in self_pairs]
        self.tool_links = [child[n] for n in tool_links]
        # the fixed base is left out of env checks, as in the other checkers
        self.static_links = frozenset(child[n] for n in self.robot.static_links if n in child)
        self.obstacle_bodies: list[int] = []
        self.tool_bodies: list[int] = []
        self.tool_T = np.zeros((0, 4, 4))
        self._kin = None

    def close(self) -> None:
        if self.cid is not None:
            self.pb.disconnect(self.cid)
            self.cid = None

    def __enter__(self) -> BulletWorld:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def _shape(self, prim) -> int:
        pb = self.pb
        if prim.type == "box":
            return pb.createCollisionShape(pb.GEOM_BOX, halfExtents=list(prim.half_extents), physicsClientId=self.cid)
        if prim.type == "cylinder":
            return pb.createCollisionShape(
                pb.GEOM_CYLINDER, radius=prim.radius, height=prim.height, physicsClientId=self.cid
            )
        if prim.type == "sphere":
            return pb.createCollisionShape(pb.GEOM_SPHERE, radius=prim.radius, physicsClientId=self.cid)
        raise TypeError(type(prim))

    def _body(self, prim, T=None) -> int:
        from elmp.geometry.transforms import matrix_to_pose_np

        p, (w, x, y, z) = matrix_to_pose_np(prim.T if T is None else T)
        return self.pb.createMultiBody(
            0, self._shape(prim), basePosition=p.tolist(), baseOrientation=[x, y, z, w], physicsClientId=self.cid
        )

    def set_problem(self, scene, tool=None) -> None:
        """Replace the obstacles and the held tool."""
        for b in self.obstacle_bodies + self.tool_bodies:
            self.pb.removeBody(b, physicsClientId=self.cid)
        obstacles = [o for o in (scene.obstacles if scene is not None else ()) if not o.is_padding]
        self.obstacle_bodies = [self._body(o) for o in obstacles]
        prims = list(tool.primitives) if tool is not None else []
        self.tool_bodies = [self._body(p) for p in prims]
        self.tool_T = np.array([p.T for p in prims]).reshape(-1, 4, 4)

    def _min_distance(self, margin: float, skip_links_a=frozenset(), **kw) -> float:
        pts = self.pb.getClosestPoints(distance=margin, physicsClientId=self.cid, **kw)
        return min((c[8] for c in pts if c[3] not in skip_links_a), default=np.inf)

    def tcp_poses(self, qs: np.ndarray) -> np.ndarray:
        """(N,dof) -> TCP poses (N,4,4) by our FK (float64)."""
        import torch

        from elmp.robot.kinematics import Kinematics

        if self._kin is None:
            self._kin = Kinematics(self.robot, torch.float64)
        with torch.no_grad():
            return self._kin(torch.as_tensor(qs))[:, self.robot.frame_index(self.robot.tcp)].numpy()

    def set_configuration(self, q, T_tcp: np.ndarray | None = None) -> None:
        """Pose the arm at q (dof,) rad, the held joints (fingers) at their values and the tool
        bodies at the TCP pose ``T_tcp`` (4,4; default FK(q))."""
        from elmp.geometry.transforms import matrix_to_pose_np

        pb, cid = self.pb, self.cid
        for j, v in zip(self.q_joints, q):
            pb.resetJointState(self.body, j, float(v), physicsClientId=cid)
        for j, v in self.held:
            pb.resetJointState(self.body, j, v, physicsClientId=cid)
        if self.tool_bodies:
            T = self.tcp_poses(np.asarray(q, dtype=np.float64)[None])[0] if T_tcp is None else T_tcp
            for b, Tp in zip(self.tool_bodies, self.tool_T):
                p, (w, x, y, z) = matrix_to_pose_np(T @ Tp)
                pb.resetBasePositionAndOrientation(b, p.tolist(), [x, y, z, w], physicsClientId=cid)

    def distances(self, qs, margin: float = 0.002) -> tuple[np.ndarray, np.ndarray]:
        """Signed distances (N,), (N,) of the closest env and self contact at each configuration.

        Only contacts closer than ``margin`` are found; +inf where there is none. Collision is a
        negative distance."""
        qs = as_configurations(qs, self.robot.dof, "qs")
        T_tcp = self.tcp_poses(qs)
        env = np.full(len(qs), np.inf)
        slf = np.full(len(qs), np.inf)
        for k, q in enumerate(qs):
            self.set_configuration(q, T_tcp[k])
            e = np.inf
            for ob in self.obstacle_bodies:
                e = min(e, self._min_distance(margin, self.static_links, bodyA=self.body, bodyB=ob))
                for a in self.tool_bodies:
                    e = min(e, self._min_distance(margin, bodyA=a, bodyB=ob))
            s = np.inf
            for la, lb in self.self_pairs:
                s = min(s, self._min_distance(margin, bodyA=self.body, bodyB=self.body, linkIndexA=la, linkIndexB=lb))
            for tb in self.tool_bodies:
                for lk in self.tool_links:
                    s = min(s, self._min_distance(margin, bodyA=tb, bodyB=self.body, linkIndexB=lk))
            env[k], slf[k] = e, s
        return env, slf
