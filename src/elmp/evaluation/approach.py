"""Goals near contact: a gripper around an object, a tool touching a surface, an insertion pose.

The planners' sphere model is conservative and their checks keep a margin (1 cm for OMPL), so a
goal the mesh checker finds free can be refused as ``goal_invalid``. :func:`mesh_valid_goals`
finds IK goals by the exact mesh check; :func:`approach` splits reaching such a goal into a
planning problem to a *pre-goal* (the TCP backed off along its own z axis, the approach direction
of grasps, tool contacts and insertions) and a straight joint-space tail from the pre-goal to the
goal. The joined path is judged by the mesh checker like every other path.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import torch

from elmp.types import Pose, Problem


def mesh_valid_goals(problem: Problem, model, n_goals: int = 1) -> np.ndarray:
    """Collision-free IK goals (G, dof) of ``problem``'s target by the mesh checker, nearest the start."""
    from elmp.robot.ik import collision_free_goals
    from elmp.robot.mesh_checker import mesh_checker

    mesh = mesh_checker(model.robot)

    def valid(Q):
        return np.array([not (r.env or r.self) for r in mesh.check_many(np.asarray(Q), problem.scene, problem.tool)])

    goals, _ = collision_free_goals(model, problem.target.matrix, problem.start, valid, n_goals=n_goals)
    return goals


def approach(problem: Problem, goal, model, approach_m: float = 0.05, env_margin: float = 0.01, step: float = 0.02):
    """-> (the problem of reaching the pre-goal, the tail (n, dof) from pre-goal to ``goal``), or
    None when ``goal`` is clear of the margin ``env_margin`` (nothing to do) or no pre-goal at
    ``approach_m`` or twice that is valid. The pre-goal: DLS IK from ``goal`` of the target with
    the TCP moved back ``approach_m`` along its z axis; the tail: joint steps of at most ``step``."""
    from elmp.experts.checker import SphereChecker
    from elmp.geometry.transforms import matrix_to_pose_np
    from elmp.robot.ik import dls_ik

    goal = np.asarray(goal, dtype=np.float64)
    checker = SphereChecker(problem.scene, problem.tool, robot=model.robot, env_margin=env_margin)
    if checker.valid(goal):
        return None
    T = problem.target.matrix
    t = {"dtype": model.dtype, "device": model.device}
    for d in (approach_m, 2 * approach_m):
        T_pre = T.copy()
        T_pre[:3, 3] -= d * T[:3, 2]
        q, res = dls_ik(model.kin, torch.as_tensor(T_pre[None], **t), torch.as_tensor(goal[None], **t), iters=60,
                        damping=1e-3)  # fmt: skip
        pre = q[0].double().cpu().numpy()
        if float(res[0]) > 1e-3 or not checker.valid(pre):
            continue
        pos, quat = matrix_to_pose_np(T_pre)
        sub = dataclasses.replace(problem, target=Pose(tuple(pos), tuple(quat)), goal_configuration=tuple(pre))
        n = max(2, int(np.ceil(np.abs(goal - pre).max() / step)) + 1)
        return sub, np.linspace(pre, goal, n)[1:]
    return None
