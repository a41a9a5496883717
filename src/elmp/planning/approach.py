"""Goals near contact: a gripper around an object, a tool touching a surface, an insertion pose.

The planners' sphere model is conservative and their checks keep a margin (1 cm for OMPL), so a
goal the mesh checker finds free can be refused as ``goal_invalid``. :func:`mesh_valid_goals`
finds IK goals by the exact mesh check; :func:`approach` splits reaching such a goal into a
planning problem to a *pre-goal* (the TCP backed off along its own z axis — the approach
direction of grasps, tool contacts and insertions —, else up, else sideways, 3–20 cm) and a
straight joint-space tail from the pre-goal to the goal that the mesh checker finds free. The
joined path is judged by the mesh checker like every other path.
"""

from __future__ import annotations

import dataclasses

import numpy as np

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


#: back-off directions tried for a pre-goal, in order: along the TCP's own z axis (the approach
#: of grasps, tool contacts and insertions), straight up in the world, then sideways in the TCP
#: frame (out of a gripper's jaws, off a surface it touches)
BACKOFFS = ("tcp-z", "world+z", "tcp+x", "tcp-x", "tcp+y", "tcp-y")


def _backoff(T: np.ndarray, how: str, d: float) -> np.ndarray:
    out = T.copy()
    if how == "world+z":
        out[2, 3] += d
    else:
        axis = "xyz".index(how[-1])
        sign = -1.0 if how[-2] == "-" else 1.0
        out[:3, 3] += sign * d * T[:3, axis]
    return out


def approach(problem: Problem, goal, model, approach_m: float = 0.05, env_margin: float = 0.01, step: float = 0.02,
             distances: tuple[float, ...] = (1.0, 2.0, 0.6, 3.0, 4.0, 0.4, 0.2),
             backoffs: tuple[str, ...] = BACKOFFS, exempt_pairs=None):  # fmt: skip
    """-> (the problem of reaching the pre-goal, the tail (n, dof) from pre-goal to ``goal``), or
    None when ``goal`` is clear of the margin ``env_margin`` (nothing to do) or no pre-goal works.
    Pre-goals: DLS IK from ``goal`` of the target with the TCP moved back ``approach_m`` times each
    of ``distances`` in each of ``backoffs`` (default :data:`BACKOFFS`); the first whose configuration clears the margin
    and whose tail (joint steps of at most ``step``) the mesh checker finds free is taken.
    ``exempt_pairs``: self pairs the sphere checks leave out (:class:`~elmp.robot.sphere_checker.SphereChecker`)."""
    from elmp.geometry.transforms import matrix_to_pose_np
    from elmp.robot.ik import dls_ik
    from elmp.robot.sphere_checker import SphereChecker
    from elmp.verification.collision import check_configurations

    goal = np.asarray(goal, dtype=np.float64)
    checker = SphereChecker(problem.scene, problem.tool, robot=model.robot, env_margin=env_margin,
                            exempt_pairs=exempt_pairs)  # fmt: skip
    if checker.valid(goal):
        return None
    import torch  # (only a goal near contact needs the IK's tensors: most calls end above)

    T = problem.target.matrix
    t = {"dtype": model.dtype, "device": model.device}
    unknown = [b for b in backoffs if b not in BACKOFFS]
    if unknown:
        raise ValueError(f"unknown back-off(s) {unknown}; known: {BACKOFFS}")
    for how in backoffs:  # one direction at a time (the first usually works): one IK batch of its distances
        cands = [_backoff(T, how, k * approach_m) for k in distances]
        seeds = torch.as_tensor(np.repeat(goal[None], len(cands), 0), **t)
        q, res = dls_ik(model.kin, torch.as_tensor(np.stack(cands), **t), seeds, iters=60, damping=1e-3)
        for T_pre, pre, r in zip(cands, q.double().cpu().numpy(), res.double().cpu().numpy()):
            if float(r) > 1e-3 or not checker.valid(pre):
                continue
            n = max(2, int(np.ceil(np.abs(goal - pre).max() / step)) + 1)
            tail = np.linspace(pre, goal, n)[1:]
            dense = np.linspace(pre, goal, 3 * (n - 1) + 1)  # the tail as the verification will see it
            env, slf, _ = check_configurations(problem, dense)
            if env.any() or slf.any():
                continue
            pos, quat = matrix_to_pose_np(T_pre)
            sub = dataclasses.replace(problem, target=Pose(tuple(pos), tuple(quat)), goal_configuration=tuple(pre))
            return sub, tail
    return None
