"""Sampling planning problems: a scene, a tool, a collision-free start and an IK-feasible target.

For one problem (as MπNets / the paper):
1. draw a scene of the family and a tool (random family and dimensions, or a given one);
2. *target*: candidate bare-gripper TCP poses from the family, backed off along their approach
   axis by the tool's reach (so the tool tip, not the TCP, sits where the family aimed); analytic
   IK over a sweep of q7; all solutions checked at once under the sphere model *with the tool*
   (clearance ``env_margin``, self-collision included); the first free one is confirmed by the
   independent mesh checker;
3. *start*: an IK solution at a pose from the family's start region when it has one, else the
   neutral configuration plus uniform noise; free under both checkers, and away from the target.

*Hard* problems back the tool off less, so the tool / gripper ends −3 cm … +10 cm from the
nearest obstacle (sphere distance; slight penetration of the target allowed, the arm itself
must be free).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from elmp.errors import InputError
from elmp.robot.description import RobotDescription, default_robot
from elmp.robot.ik import analytic_ik, free_joint_samples
from elmp.robot.mesh_checker import mesh_checker
from elmp.robot.sphere_checker import SphereChecker
from elmp.robot.spheres import sphere_model
from elmp.types import Pose, Problem


@dataclass(frozen=True)
class SamplingConfig:
    env_margin: float = 0.01  # sphere clearance (m) of start and target
    self_margin: float = 0.0
    n_target_candidates: int = 12  # candidate poses per round
    n_q7: int = 4  # q7 values swept per candidate pose
    start_noise: float = 0.25  # neutral + U(-a, a)^7
    n_start_candidates: int = 16
    min_start_target_distance: float = 0.10  # TCP distance (m)
    max_rounds: int = 6  # candidate rounds per scene before a new scene is drawn
    tool_patience: int = 4  # with tool="random", a new tool after this many failed scenes
    max_scenes: int = 50
    hard_distance: tuple[float, float] = (-0.03, 0.10)
    mesh_check: bool = True


class ProblemSampler:
    """Samples problems of any registered family; holds the models it reuses across problems."""

    def __init__(self, robot: RobotDescription | None = None, config: SamplingConfig = SamplingConfig()):
        self.robot = robot or default_robot()
        self.cfg = config
        self.checker = mesh_checker(self.robot) if config.mesh_check else None
        sm = sphere_model(self.robot)
        gripper = self.robot.gripper_links
        self._n_spheres = sm.count
        self._ee_spheres = np.array([i for i, k in enumerate(sm.link) if sm.links[k] in gripper], dtype=np.int64)
        self._arm_spheres = np.array([i for i, k in enumerate(sm.link) if sm.links[k] not in gripper], dtype=np.int64)

    # ------------------------------------------------------------------ public
    def sample(
        self, env: str, rng: np.random.Generator, tool="random", hard: bool = False, problem_id: str | None = None
    ) -> Problem:
        from elmp.scenes import sample_environment

        tool_obj = self._resolve_tool(tool, rng)
        for n_scene in range(self.cfg.max_scenes):
            if tool == "random" and n_scene and n_scene % self.cfg.tool_patience == 0:
                tool_obj = self._resolve_tool(tool, rng)  # this tool does not fit this family well
            es = sample_environment(env, rng)
            spheres = SphereChecker(es.scene, tool_obj, robot=self.robot)  # the sphere model, compiled
            found = self._target(es, tool_obj, rng, hard, spheres)
            if found is None:
                continue
            q_goal, T_goal = found
            q_start = self._start(es, tool_obj, rng, T_goal, spheres)
            if q_start is None:
                continue
            return Problem(
                id=problem_id or f"{env}-{int(rng.integers(1 << 31)):010d}",
                env=env,
                scene=es.scene,
                tool=tool_obj,
                start=tuple(float(x) for x in q_start),
                target=Pose.from_matrix(T_goal),
                hard=hard,
                goal_configuration=tuple(float(x) for x in q_goal),
            )
        which = f" ({problem_id})" if problem_id else ""
        raise InputError(
            f"could not sample a {env} problem{which} for robot {self.robot.name} in {self.cfg.max_scenes} scenes: "
            "the family's targets may lie out of this robot's reach with this tool", "env"
        )  # fmt: skip

    # ------------------------------------------------------------------ pieces
    def _resolve_tool(self, tool, rng):
        from elmp.tools import make_tool, sample_tool
        from elmp.tools.tool import Tool

        if tool is None or tool == "none":
            return None
        if isinstance(tool, Tool):
            return tool
        if tool == "random":
            return sample_tool(rng)
        if isinstance(tool, str):
            return make_tool(tool)
        raise InputError(f"tool must be 'random', 'none', a tool name or a Tool, got {tool!r}", "tool")

    def _ik_all(self, poses: np.ndarray, rng) -> tuple[np.ndarray, np.ndarray]:
        """poses (P,4,4) -> solutions (K,7) and the pose index (K,) of each: the robot's analytic
        IK over ``n_q7`` values of its free joint, else damped least squares from ``n_q7`` seeds."""
        if self.robot.analytic_ik is None:  # (torch, for the arms without an analytic solver)
            import torch

            from elmp.robot.ik import numerical_ik
            from elmp.robot.model import robot_model

            return numerical_ik(robot_model(torch.float64, robot=self.robot), poses, self.cfg.n_q7, rng)
        qs, idx = [], []
        for i, T in enumerate(poses):
            s = analytic_ik(self.robot, T, free_joint_samples(self.robot, self.cfg.n_q7, rng))
            qs.append(s)
            idx.append(np.full(len(s), i))
        if not qs:
            return np.zeros((0, self.robot.dof)), np.zeros(0, dtype=int)
        return np.concatenate(qs), np.concatenate(idx)

    def _target(self, es, tool, rng, hard, spheres: SphereChecker):
        from elmp.tools import tool_reach

        reach = 0.0 if tool is None else tool_reach(tool)
        m = self._n_spheres
        for _ in range(self.cfg.max_rounds):
            poses = es.sample_targets(rng, self.cfg.n_target_candidates).copy()
            back = reach
            if hard:  # stop short: the tool tip ends between -3 and +10 cm of the aimed point
                back = reach + rng.uniform(*self.cfg.hard_distance, size=len(poses)) - 0.02
            poses[:, :3, 3] -= np.asarray(back)[..., None] * poses[:, :3, 2]
            qs, idx = self._ik_all(poses, rng)
            if not len(qs):
                continue
            env, selfd, _ = spheres.distances_many(qs)
            self_ok = selfd > self.cfg.self_margin
            if hard:
                arm_ok = env[:, self._arm_spheres].min(1) > self.cfg.env_margin
                tip = np.concatenate([env[:, self._ee_spheres], env[:, m:]], 1).min(1)
                lo, hi = self.cfg.hard_distance
                ok = arm_ok & self_ok & (tip >= lo) & (tip <= hi)
            else:
                ok = (env.min(1) > self.cfg.env_margin) & self_ok
            for k in np.flatnonzero(ok).tolist():
                if self._mesh_ok(qs[k], es.scene, tool, arm_only=hard):
                    return qs[k], poses[idx[k]]
        return None

    def _start(self, es, tool, rng, T_goal, spheres: SphereChecker):
        for _ in range(self.cfg.max_rounds):
            if es.sample_starts is not None and rng.uniform() < 0.8:
                poses = es.sample_starts(rng, 8).copy()
                if tool is not None:
                    from elmp.tools import tool_reach

                    poses[:, :3, 3] -= tool_reach(tool) * poses[:, :3, 2]
                qs, _ = self._ik_all(poses, rng)
            else:
                a = self.cfg.start_noise
                qs = self.robot.neutral + rng.uniform(-a, a, size=(self.cfg.n_start_candidates, self.robot.dof))
                qs = np.clip(qs, self.robot.lower, self.robot.upper)
            if not len(qs):
                continue
            env, selfd, tcp = spheres.distances_many(qs)
            ok = (env.min(1) > self.cfg.env_margin) & (selfd > self.cfg.self_margin)
            far = np.linalg.norm(tcp - T_goal[:3, 3], axis=1) > self.cfg.min_start_target_distance
            for k in np.flatnonzero(ok & far).tolist():
                if self._mesh_ok(qs[k], es.scene, tool):
                    return qs[k]
        return None

    def _mesh_ok(self, q, scene, tool, arm_only: bool = False) -> bool:
        if self.checker is None:
            return True
        rep = self.checker.check(q, scene, tool if not arm_only else None)
        if rep.self:
            return False
        if arm_only:
            gripper = set(self.robot.gripper_links)
            if tool is not None and self.checker.check(q, None, tool).self:
                return False
            return not any(body not in gripper for body, _ in rep.env_pairs)
        return not rep.env


def check_env(env: str) -> None:
    from elmp.scenes.registry import FAMILIES

    if env != "mixed" and env not in FAMILIES:
        raise InputError(f"unknown env {env!r}; known: {sorted(FAMILIES)} or 'mixed'", "env")


def sample_problem_at(
    env: str, seed: int, i: int, tool="random", hard: bool = False, sampler: ProblemSampler | None = None
) -> Problem:
    """Problem i of the set (env, seed): the same problem wherever and in whatever order it is
    drawn (its RNG is seeded by (seed, i)); id ``{family}-{seed}-{i:06d}``."""
    from elmp.scenes import TRAINING_ENVS

    check_env(env)
    e = TRAINING_ENVS[i % len(TRAINING_ENVS)] if env == "mixed" else env
    sampler = sampler or ProblemSampler()
    return sampler.sample(e, np.random.default_rng([seed, i]), tool=tool, hard=hard, problem_id=f"{e}-{seed}-{i:06d}")


def sample_problems(
    env: str, n: int, seed: int, tool="random", hard: bool = False, sampler: ProblemSampler | None = None, progress=None
) -> list[Problem]:
    """n problems of family ``env`` (or ``mixed``: cycling through the training families),
    deterministic in ``seed``; ids are ``{env}-{seed}-{i:06d}``."""
    check_env(env)
    sampler = sampler or ProblemSampler()
    out = []
    for i in range(n):
        out.append(sample_problem_at(env, seed, i, tool, hard, sampler))
        if progress is not None:
            progress(i + 1)
    return out
