"""Closed-loop rollout of a policy network on a batch of problems (no gradients).

Each step is the policy's one step (:class:`elmp.policy.step.PolicyStep`): observation at q →
Δq → (near the target, homing's straight step to the goal configuration) → clamp to the limits →
(optionally, the clearance projection of :mod:`elmp.policy.clearance`). A problem
stops (its q is held) once its TCP is within ``pos_tol`` and ``rot_tol_deg`` of the target, or at
``max_steps``. Used by BC validation here; the evaluation protocol (mesh checker, metrics) and
APG's differentiable rollout build on the same step.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from elmp.protocol import MAX_STEPS, ORIENTATION_TOLERANCE_DEG, POSITION_TOLERANCE_M

if TYPE_CHECKING:  # (annotations only: rollout_numpy runs without torch)
    import torch


@dataclass
class RolloutResult:
    configurations: list[np.ndarray]  # per problem (T_i, dof): start, …, the step that reached
    reached: np.ndarray  # (B,) bool: within tolerance before the step cap
    position_error: np.ndarray  # (B,) m, at the last configuration
    rotation_error_deg: np.ndarray  # (B,)
    first_action_time_s: float  # statics + first observation + first forward, whole batch
    total_time_s: float
    #: with ``teacher``: per problem (T_i − 1, dof), the configuration the policy's step (homing,
    #: clamp, clearance projection) reaches from each visited state but the last
    labels: list[np.ndarray] | None = None


def pose_errors(T: torch.Tensor, T_target: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """T, T_target (B,4,4) -> position error (B,) m and geodesic rotation error (B,) degrees."""
    import torch

    dp = (T[:, :3, 3] - T_target[:, :3, 3]).norm(dim=-1)
    R = T[:, :3, :3].transpose(1, 2) @ T_target[:, :3, :3]
    cos = ((R.diagonal(dim1=1, dim2=2).sum(-1) - 1) / 2).clamp(-1, 1)
    return dp, torch.rad2deg(torch.arccos(cos))


def target_matrices(problems, dtype=None, device="cpu") -> torch.Tensor:
    """The problems' target TCP poses (B, 4, 4) as a tensor (default float32)."""
    import torch

    return torch.as_tensor(np.stack([p.target.matrix for p in problems]), dtype=dtype or torch.float32, device=device)


def rollout(
    net,
    builder,
    problems,
    max_steps: int = MAX_STEPS,
    pos_tol: float = POSITION_TOLERANCE_M,
    rot_tol_deg: float = ORIENTATION_TOLERANCE_DEG,
    seed: int = 0,
    statics: dict[str, torch.Tensor] | None = None,
    action_noise=None,
    noise_seed: int = 0,
    clearance=None,
    clearance_clouds: dict | None = None,
    clearance_seeds=None,
    homing=None,
    teacher: bool = False,
    stall: tuple[int, float, float] | None = None,
    numpy_step: bool = True,
) -> RolloutResult:
    """Roll ``net`` (a policy network of any kind) out on ``problems`` with ``builder`` (its
    ObservationBuilder): the problems are encoded once (:meth:`Policy.context`), then stepped.

    ``action_noise`` (B,) (optional): per-row standard deviation of a Gaussian perturbation of
    every action, in units of the network's per-joint ``action_scale`` (0 = the policy's own
    action), drawn from ``noise_seed``: diverse proposals for test-time selection.

    ``clearance`` (a :class:`~elmp.policy.clearance.ClearanceConfig`, optional): after each step,
    project the proposed configuration away from the observed scene cloud
    (:class:`~elmp.policy.clearance.CloudClearance`); None or 0 iterations: the network alone.
    ``clearance_clouds``: its clouds (:func:`~elmp.policy.clearance.clearance_clouds`), or else
    sampled here (their time counts) from each problem's scene with ``clearance_seeds`` (B,)
    (default: seeds from ``(seed, b)``). ``homing`` (a :class:`~elmp.policy.config.HomingConfig`,
    optional): near the target, step straight towards the goal configuration instead of asking
    the network (goal-configuration networks only).

    ``teacher``: the rollout follows the network alone (clamped, no homing, no projection) and
    labels every visited state with the configuration the policy *with* ``homing`` and
    ``clearance`` would step to from it (``RolloutResult.labels``): the on-policy labels of
    teacher–student rounds (:mod:`elmp.training.distill`).

    ``stall`` ``(steps, rad, metres)`` (optional): a problem whose joints have all moved less than
    ``rad`` over the last ``steps`` steps while its TCP is farther than ``metres`` from the target
    stops there, not reached — a rollout pinned against an obstacle (its projection undoing each
    step) would otherwise run to ``max_steps``; None: every problem runs to the target or the cap.

    ``numpy_step``: on the CPU, a ``local`` network (not ``torch.compile``d) steps through
    :class:`~elmp.policy.fast.NumpyStep` (the same arithmetic compiled, ~5x faster at batch 1;
    equal to float32 rounding); False: always the tensor step."""
    import torch

    with torch.no_grad():
        return _rollout(net, builder, problems, max_steps, pos_tol, rot_tol_deg, seed, statics, action_noise,
                        noise_seed, clearance, clearance_clouds, clearance_seeds, homing, teacher, stall,
                        numpy_step)  # fmt: skip


def _rollout(net, builder, problems, max_steps, pos_tol, rot_tol_deg, seed, statics, action_noise, noise_seed,
             clearance, clearance_clouds, clearance_seeds, homing, teacher, stall,
             numpy_step) -> RolloutResult:  # fmt: skip
    """:func:`rollout` (under no_grad)."""
    import torch

    from elmp.policy.networks import Policy
    from elmp.policy.observation import stack_statics
    from elmp.policy.step import PolicyStep

    model = builder.model
    dt, dev = model.dtype, model.device
    t0 = time.perf_counter()
    if statics is None:
        rng = np.random.default_rng(seed)
        statics = stack_statics([builder.statics(p, rng) for p in problems], device=dev)
    T_target = target_matrices(problems, dt, dev)
    B = len(problems)
    was_training = net.training
    net.eval()
    policy = Policy(net, builder)
    ctx = policy.context(statics)
    fast = None
    if numpy_step and dev.type == "cpu" and policy.local:
        from elmp.policy.fast import NumpyStep, supports
        from elmp.policy.networks import is_compiled

        if supports(net) and not is_compiled(net):
            fast = NumpyStep(policy, ctx)
    guard = None
    if clearance is not None and clearance.active:
        from elmp.policy.clearance import clearance_clouds as sample_clouds
        from elmp.policy.clearance import clearance_for

        if clearance.cloud_points > 0 and clearance_clouds is None:
            if clearance_seeds is None:
                clearance_seeds = [int(np.random.SeedSequence([seed, b]).generate_state(1)[0]) for b in range(B)]
            clearance_clouds = sample_clouds(problems, clearance.cloud_points, clearance_seeds)
        from elmp.policy.clearance import cloud_radii

        guard = clearance_for(model, clearance, statics, T_target[:, :3, 3], clearance_clouds,
                              torch.as_tensor(cloud_radii(problems)))  # fmt: skip
    home_goal = None
    if homing is not None and homing.active and getattr(builder, "goal_q", False):
        home_goal = statics["goal_q"].to(dtype=dt, device=dev)
    policy_step = PolicyStep(policy, homing, home_goal, guard)
    noise = None
    if action_noise is not None and np.any(np.asarray(action_noise) != 0):  # (all zero: the policy's own actions)
        noise = torch.as_tensor(action_noise, dtype=dt, device=dev).reshape(B, 1) * net.action_scale.to(dt)
        gen = torch.Generator(device=dev).manual_seed(int(noise_seed))
    # the loop runs on numpy arrays (the model's dtype) with the compiled FK; the network's step on
    # the model's device (or NumpyStep), the projection in numpy on the CPU (else through tensors)
    npdt = torch.empty((), dtype=dt).numpy().dtype

    def delta_of(q, frames):
        if fast is not None:
            delta = fast(q, frames)
        else:
            with torch.inference_mode():  # (the network's step alone: less dispatch than under no_grad)
                delta = policy_step.delta(torch.from_numpy(q).to(dev), torch.from_numpy(frames).to(dev), ctx)
            delta = delta.cpu().numpy()
        if noise is not None:
            delta = delta + (noise * torch.randn(delta.shape, generator=gen, dtype=dt, device=dev)).cpu().numpy()
        return delta

    try:
        return _loop(model.robot, model.tcp_index, problems, T_target.cpu().numpy(), npdt, delta_of, policy_step,
                     guard is not None, max_steps, pos_tol, rot_tol_deg, stall, teacher, t0)  # fmt: skip
    finally:
        net.train(was_training)


def _loop(robot, tcp: int, problems, targets, npdt, delta_of, policy_step, projected: bool, max_steps: int,
          pos_tol: float, rot_tol_deg: float, stall, teacher: bool, t0: float) -> RolloutResult:  # fmt: skip
    """The closed loop of :func:`rollout` and :func:`rollout_numpy` on numpy arrays of dtype
    ``npdt``: the compiled FK and the stopping test, ``delta_of(q, frames)`` the network's Δq
    (numpy), ``policy_step`` (:class:`~elmp.policy.step.PolicyStep`) homing, clamp and the
    projection of the rows still moving (``projected``)."""
    from elmp.robot.compiled import fk_tcp_errors

    Tg64 = np.ascontiguousarray(targets, dtype=np.float64)
    B = len(problems)
    q = np.stack([p.start for p in problems]).astype(npdt)
    active = np.ones(B, dtype=bool)
    reached = np.zeros(B, dtype=bool)
    history = [q.copy()]
    stop_at = np.full(B, max_steps, dtype=np.int64)
    first_action = None
    labels = [] if teacher else None
    for step in range(max_steps + 1):
        frames, dp, dr = fk_tcp_errors(robot, q, tcp, Tg64)
        frames = frames.astype(npdt)
        now = active & (dp < pos_tol) & (dr < rot_tol_deg)
        if now.any():
            stop_at[now] = step
            reached |= now
            active &= ~now
        if stall is not None and step >= stall[0]:
            moved = np.abs(q - history[step - stall[0]]).max(-1)
            stuck = active & (moved < stall[1]) & (dp > stall[2])
            if stuck.any():
                stop_at[stuck] = step
                active &= ~stuck
        if step == max_steps or not active.any():
            break
        delta = delta_of(q, frames)
        if first_action is None:
            first_action = time.perf_counter() - t0
        live = np.flatnonzero(active) if projected else None  # (projected: the rows still moving)
        q_next = policy_step(q, delta, dp, live)
        if teacher:  # the label is the helped step; the state follows the network alone
            labels.append(q_next.copy())
            q_next = policy_step.clamp(q, delta)
        q = np.where(active[:, None], q_next, q).astype(npdt, copy=False)
        history.append(q.copy())
    H = np.stack(history, 1)  # (B, steps+1, dof)
    configs = [H[b, : min(stop_at[b], H.shape[1] - 1) + 1] for b in range(B)]
    if teacher:
        L = np.stack(labels, 1) if labels else np.zeros((B, 0, H.shape[2]), npdt)
        labels = [L[b, : len(configs[b]) - 1] for b in range(B)]
    return RolloutResult(
        configurations=configs,
        reached=reached,
        position_error=dp,
        rotation_error_deg=dr,
        first_action_time_s=float(first_action or 0.0),
        total_time_s=time.perf_counter() - t0,
        labels=labels,
    )


def rollout_numpy(policy, problems, statics, max_steps: int = MAX_STEPS, pos_tol: float = POSITION_TOLERANCE_M,
                  rot_tol_deg: float = ORIENTATION_TOLERANCE_DEG, clearance=None, clearance_clouds: dict | None = None,
                  homing=None, stall: tuple[int, float, float] | None = None) -> RolloutResult:  # fmt: skip
    """:func:`rollout` of a :class:`~elmp.policy.bundle.NumpyPolicy` without torch: ``statics`` a
    list of :class:`~elmp.policy.observation.Statics`, ``clearance_clouds`` the numpy clouds of
    :func:`~elmp.policy.clearance.clearance_clouds_np` (needed when the projection samples its own);
    no action noise and no teacher labels (those take :func:`rollout`). The same step as
    :func:`rollout` with the numpy step (equal to float32 rounding: tested)."""
    from elmp.policy.fast import NumpyStep
    from elmp.policy.step import PolicyStep

    t0 = time.perf_counter()
    tables = policy.model
    ctx = policy.context(statics)
    fast = NumpyStep(policy, ctx)
    targets = np.stack([p.target.matrix for p in problems]).astype(np.float32)  # (as target_matrices: float32)
    guard = None
    if clearance is not None and clearance.active:
        from elmp.policy.clearance import CloudClearance, cloud_radii

        tool = np.stack([s.tool_spheres for s in statics])
        if clearance.cloud_points > 0:
            if clearance_clouds is None:
                raise ValueError("rollout_numpy: the projection's clouds are needed when cloud_points > 0")
            cl = clearance_clouds
        else:
            cl = {"scene": np.stack([s.scene for s in statics]), "has_scene": np.array([s.has_scene for s in statics]),
                  "point_radius": np.asarray(cloud_radii(problems))}  # fmt: skip
        guard = CloudClearance.from_arrays(tables, cl["scene"], tool, cl["has_scene"], clearance,
                                           targets[:, :3, 3], cl["point_radius"])  # fmt: skip
    home_goal = None
    if homing is not None and homing.active and policy.builder.goal_q:
        home_goal = np.stack([s.goal_q for s in statics]).astype(np.float32)
    policy_step = PolicyStep(policy, homing, home_goal, guard)
    return _loop(tables.robot, tables.tcp_index, problems, targets, np.float32, fast, policy_step,
                 guard is not None, max_steps, pos_tol, rot_tol_deg, stall, False, t0)  # fmt: skip


def sphere_collisions(model, problems, configurations: list[np.ndarray]) -> np.ndarray:
    """(B,) bool: does any waypoint of each path collide under the sphere model (env or self)?"""
    import torch

    from elmp.geometry.sdf import pack_scenes
    from elmp.robot.model import pack_tool_spheres

    out = np.zeros(len(problems), dtype=bool)
    for b, (p, c) in enumerate(zip(problems, configurations)):
        q = torch.as_tensor(c, dtype=model.dtype, device=model.device)
        scenes = pack_scenes([p.scene] * len(q), dtype=model.dtype, device=model.device)
        tools = pack_tool_spheres([p.tool] * len(q), dtype=model.dtype, device=model.device)
        out[b] = not bool(model.collision_free(q, scenes, tools).all())
    return out
