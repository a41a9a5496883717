"""Analytical Policy Gradient fine-tuning: ``train_apg(cfg, checkpoint) -> checkpoint``, ``elmp finetune``.

No expert data anywhere: each iteration samples fresh problems (or reads them from a problem
file), unrolls the policy ``horizon`` steps through the differentiable kinematics — observation
at q_t (robot and tool points from FK) → Δq_t → q_{t+1} = clamp(q_t + Δq_t) — and
backpropagates the paper's planning objective through time into the weights:

    w_target L_target + w_col (L_env + L_self) + w_smooth L_smooth [+ w_cartesian L_cartesian]

with L_target = ‖p_H − p*‖² + λ_rot ‖R_H − R*‖_F² (chordal), L_env = Σ_t Σ_k ReLU(ε − Φ_k(q_t))
over every robot + tool sphere, L_self the same hinge on the self pairs, L_smooth =
1/H Σ_t (λ_vel ‖Δq_t‖² + λ_acc ‖Δq_{t+1} − Δq_t‖²) and, for "APG-Cartesian", L_cartesian =
Σ_t ‖p_{t+1} − p_t‖ (TCP path length). Every term is averaged over the batch.

Memory over the horizon: with activation checkpointing each step (observation + network) keeps
only its inputs and recomputes its activations in the backward pass. By default a network says
whether it needs that (its ``checkpoint_steps`` attribute; PointNet++ kinds do: every step holds
several set abstractions over the whole cloud; the ``local`` kind does not: its per-step
activations are small, and the recompute would cost time for memory it does not need);
``checkpoint_steps=True/False`` forces it.
"""

from __future__ import annotations

import os
import time
from dataclasses import asdict, dataclass

import numpy as np
import torch
from torch.utils.checkpoint import checkpoint as activation_checkpoint

from elmp.errors import InputError
from elmp.training.config import APG_SEED_BASE, TARGET_FORMS, APGConfig, APGLossWeights  # noqa: F401  (their home)

APG_CSV_FIELDS = (
    "step", "loss", "target", "env", "self", "smooth", "cartesian", "teacher", "position_error", "rotation_error_deg",
    "collision_fraction", "grad_norm", "lr", "s_per_iteration", "peak_rss_mb",
    "val_success", "val_reached", "val_collision", "val_position_error",
)  # fmt: skip

_MARGINS: dict = {}


def _cached_margins(model, epsilon: float) -> torch.Tensor:
    """self_margins once per (robot, sphere model, ε) in this process (~5 s on one core)."""
    key = (model.robot.name, tuple(model.self_pairs.shape), float(model.sphere_radii.sum()), float(epsilon))
    if key not in _MARGINS:
        _MARGINS[key] = self_margins(model, epsilon).cpu()
    return _MARGINS[key].to(dtype=model.dtype, device=model.device)


def self_margins(model, epsilon: float, n: int = 20_000, quantile: float = 0.01, seed: int = 0) -> torch.Tensor:
    """Per-pair margins (P,) of the self-collision hinge. A pair closer than ε in more than half
    of n random self-collision-free configurations is *structurally* near (MoveIt would call it
    "usually in collision"): its margin is its own q-quantile distance over those configurations
    (floored at 0); every other pair keeps ε.

    On the Panda's fitted spheres two link5–link7 pairs are such: one sits within ε = 3 cm in
    every configuration (1.6 cm along all 20,000 waypoints of the expert data), one in 70 %.
    With one global ε their hinge is a constant bias (≈ 2.5 per 69-step rollout, most of the self
    term) whose gradient pushes every step's joints with no collision to avoid."""
    g = torch.Generator().manual_seed(seed)
    lo, hi = model.lower.double().cpu(), model.upper.double().cpu()
    q = (lo + (hi - lo) * torch.rand(n, len(lo), generator=g, dtype=torch.float64)).to(model.dtype)
    with torch.no_grad():
        d = torch.cat([model.self_distance(model.frames(c.to(model.device))).cpu() for c in q.split(4096)])
    eps = torch.full((d.shape[1],), float(epsilon), dtype=torch.float64)
    d = d[d.amin(1) > 0].double()
    if len(d) >= 100:
        structural = (d < epsilon).double().mean(0) > 0.5
        near = torch.quantile(d, quantile, dim=0).clamp(0.0, float(epsilon))
        eps = torch.where(structural, near, eps)
    return eps.to(dtype=model.dtype, device=model.device)


def target_loss(T: torch.Tensor, T_target: torch.Tensor, lambda_rot: float, form: str = "squared") -> torch.Tensor:
    """T, T_target (B,4,4) -> (B,): ``"squared"`` (the paper's) ‖p − p*‖² + λ_rot ‖R − R*‖_F²;
    ``"distance"`` ‖p − p*‖ + λ_rot ‖R − R*‖_F, whose gradient keeps its size near the target
    (the squared form's vanishes: 2·0.01 per metre at 1 cm, where the hinges still push)."""
    dp = (T[:, :3, 3] - T_target[:, :3, 3]).square().sum(-1)
    dr = (T[:, :3, :3] - T_target[:, :3, :3]).square().sum((-1, -2))
    if form == "squared":
        return dp + lambda_rot * dr
    if form == "distance":
        return dp.clamp_min(1e-12).sqrt() + lambda_rot * dr.clamp_min(1e-12).sqrt()
    raise InputError(f"unknown target loss form {form!r}; use squared or distance", "target_form")


@dataclass
class RolloutLosses:
    loss: torch.Tensor  # scalar, weighted
    terms: dict  # name -> scalar tensor (unweighted, batch means)
    q: torch.Tensor  # (B, H+1, dof)
    position_error: torch.Tensor  # (B,) at step H
    rotation_error_deg: torch.Tensor  # (B,)
    collided: torch.Tensor  # (B,) bool: some sphere penetrated (Φ < 0) at some step


def wants_checkpointing(net) -> bool:
    """Whether APG should checkpoint ``net``'s steps (a DDP wrapper asks the wrapped network):
    its ``checkpoint_steps`` attribute, True for networks that do not say."""
    return bool(getattr(getattr(net, "module", net), "checkpoint_steps", True))


def teacher_step(guard, q_student: torch.Tensor) -> torch.Tensor:
    """The teacher's configuration after a step: the clearance projection of the configuration
    the network's step reached (exactly what ``--planner policy`` executes there, before homing),
    without gradient."""
    with torch.no_grad():
        return guard.project(q_student.detach())


def apg_rollout(
    net,
    builder,
    q0: torch.Tensor,
    statics: dict[str, torch.Tensor],
    scenes,
    T_target: torch.Tensor,
    horizon: int,
    w: APGLossWeights,
    checkpoint_steps: bool | None = None,
    amp=None,
    clearance=None,
    clearance_clouds: dict | None = None,
    follow_projection: bool = True,
) -> RolloutLosses:
    """Differentiable H-step rollout and the APG objective.

    q0 (B,dof); statics stacked (B,...); scenes PackedScenes (B rows); T_target (B,4,4);
    ``checkpoint_steps`` None: :func:`wants_checkpointing` of ``net``; ``clearance`` (a
    :class:`~elmp.policy.clearance.ClearanceConfig`, optional): roll out as the planners do, with
    the clearance projection after each step — its correction enters the state but not the
    gradient (straight-through: the projection's own Jacobian would need second derivatives of
    the kinematics), so the network learns from the states it meets when deployed with it;
    ``clearance_clouds`` its clouds (:func:`~elmp.policy.clearance.clearance_clouds`) when its
    ``cloud_points`` > 0. ``follow_projection`` False: the projection only labels (the teacher of
    ``w.w_teacher``: ``Σ_t ‖q_t − teacher_step(q_t)‖² / H`` on the states the network alone
    reaches, DAgger's on-policy labels), the rollout follows the network."""
    from contextlib import nullcontext

    from elmp.policy.networks import Policy
    from elmp.policy.rollout import pose_errors
    from elmp.policy.step import PolicyStep

    model = builder.model
    amp = amp or nullcontext()
    tool_spheres = statics["tool_spheres"].to(q0.dtype)
    policy = Policy(net, builder)
    with amp:
        ctx = policy.context(statics)  # once per rollout (the local kind encodes the scene here)

    def step(q: torch.Tensor, frames: torch.Tensor):
        with amp:
            delta = policy_step.delta(q, frames, ctx)
        return delta

    eps_self = torch.full((model.self_pairs.shape[0],), w.epsilon, dtype=q0.dtype, device=q0.device)
    if w.self_margins:
        eps_self = _cached_margins(model, w.epsilon).to(q0.dtype)
    if tool_spheres.shape[1]:  # tool pairs (every tool sphere x every tool-hit sphere, see self_distance) keep ε
        n_tool = tool_spheres.shape[1] * len(model.tool_hit_spheres)
        eps_self = torch.cat([eps_self, eps_self.new_full((n_tool,), w.epsilon)])
    if checkpoint_steps is None:
        checkpoint_steps = wants_checkpointing(net)
    from elmp.policy.clearance import clearance_for

    guard = clearance_for(model, clearance, statics, T_target[:, :3, 3], clearance_clouds)
    policy_step = PolicyStep(policy, projection=guard)  # (no homing: APG learns the whole approach)
    q = q0
    qs, deltas = [q0], []
    env_h, self_h = q0.new_zeros(q0.shape[0]), q0.new_zeros(q0.shape[0])
    collided = torch.zeros(q0.shape[0], dtype=torch.bool, device=q0.device)
    teach = q0.new_zeros(q0.shape[0])
    tcp_path = []
    frames = frames0 = model.frames(q0)  # FK once per configuration: the step's input and the losses'
    for _t in range(horizon):
        if checkpoint_steps and torch.is_grad_enabled():
            delta = activation_checkpoint(step, q, frames, use_reentrant=False)
        else:
            delta = step(q, frames)
        q = policy_step.clamp(q, delta)
        deltas.append(q - qs[-1])  # the network's increment as applied (after the clamp, before any projection:
        # smoothing the projected one would pull the network's step against the correction)
        if guard is not None and w.w_teacher > 0:
            teach = teach + (q - teacher_step(guard, q)).square().sum(-1)
        if guard is not None and follow_projection:
            q = q + (policy_step.project(q) - q).detach()  # straight-through
        qs.append(q)
        frames = model.frames(q)
        d_env = model.env_distance(frames, scenes, tool_spheres)
        d_self = model.self_distance(frames, tool_spheres)
        env_h = env_h + torch.relu(w.epsilon - d_env).sum(-1)
        self_h = self_h + torch.relu(eps_self - d_self).sum(-1)
        collided |= (d_env.detach().amin(-1) < 0) | (d_self.detach().amin(-1) < 0)
        if w.w_cartesian > 0:
            tcp_path.append(model.tcp(frames)[:, :3, 3])
    T_H = model.tcp(frames)
    tgt = target_loss(T_H, T_target, w.lambda_rot, w.target_form)
    D = torch.stack(deltas, 1)  # (B,H,dof)
    smooth = w.lambda_vel * D.square().sum(-1).mean(1)
    if horizon > 1:
        smooth = smooth + w.lambda_acc * (D[:, 1:] - D[:, :-1]).square().sum(-1).sum(1) / horizon
    terms = {"target": tgt.mean(), "env": env_h.mean(), "self": self_h.mean(), "smooth": smooth.mean()}
    loss = w.w_target * terms["target"] + w.w_col * (terms["env"] + terms["self"]) + w.w_smooth * terms["smooth"]
    if guard is not None and w.w_teacher > 0:
        terms["teacher"] = (teach / horizon).mean()
        loss = loss + w.w_teacher * terms["teacher"]
    if w.w_cartesian > 0:
        p0 = model.tcp(frames0)[:, :3, 3]
        P = torch.stack([p0, *tcp_path], 1)
        cart = (P[:, 1:] - P[:, :-1]).square().sum(-1).clamp_min(1e-12).sqrt().sum(1)
        terms["cartesian"] = cart.mean()
        loss = loss + w.w_cartesian * terms["cartesian"]
    with torch.no_grad():
        dp, dr = pose_errors(T_H, T_target)
    return RolloutLosses(loss, terms, torch.stack(qs, 1), dp, dr, collided)


class ProblemStream:
    """Training problems for APG, never expert data: problem i of (env, seed) sampled on demand,
    cycling over the families, or the problems of a file (cycled in a seeded order)."""

    def __init__(self, cfg: APGConfig):
        self.cfg = cfg
        self._file = None
        if cfg.problems:
            from elmp.problems.io import load_problems

            self._file = list(load_problems(cfg.problems).problems)
            if not self._file:
                raise InputError(f"{cfg.problems} holds no problems", "problems")
            from elmp.problems.seeds import check_training_ids

            check_training_ids([p.id for p in self._file], f"APG problems {cfg.problems}")
        self._sampler = None

    def batch(self, step: int, size: int, rank: int = 0, world: int = 1) -> list:
        """Problems of one iteration: item i from the file (a seeded cycle through it) with
        probability ``problems_fraction``, else problem i sampled fresh (deterministic in i)."""
        ids = [(step * world + rank) * size + j for j in range(size)]
        if self._file is None:
            return [self._sampled(i) for i in ids]
        perm = np.random.default_rng(self.cfg.seed).permutation(len(self._file))
        frac = self.cfg.problems_fraction
        return [self._file[perm[i % len(perm)]] if frac >= 1.0 or np.random.default_rng([self.cfg.seed, i, 2]).random()
                < frac else self._sampled(i) for i in ids]  # fmt: skip

    def _sampled(self, i: int):
        from elmp.problems.sampling import ProblemSampler, sample_problem_at
        from elmp.problems.seeds import family_seed

        self._sampler = self._sampler or ProblemSampler()
        env = self.cfg.envs[i % len(self.cfg.envs)]
        hard = bool(np.random.default_rng([self.cfg.seed, i, 1]).random() < self.cfg.hard_fraction)
        # one seed per family, from its name: problem i of a family is the same whatever the family list
        seed = family_seed(env, self.cfg.seed)
        return sample_problem_at(env, seed, i // len(self.cfg.envs), tool=self.cfg.tool, hard=hard,
                                 sampler=self._sampler)  # fmt: skip


def _peak_rss_mb() -> float:
    import resource

    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def train_apg(cfg: APGConfig, checkpoint: str | dict) -> dict:
    """Fine-tune the policy of ``checkpoint`` (BC, APG, or fresh) with APG, on problems of the
    checkpoint's robot; returns the final checkpoint dict (written to ``cfg.out``; rerun to resume
    from it)."""
    from elmp.policy.checkpoint import load_checkpoint
    from elmp.robot.description import use_robot

    ck = load_checkpoint(checkpoint) if isinstance(checkpoint, str) else checkpoint
    with use_robot(ck.get("robot", "panda")):
        return _train_apg(cfg, ck)


def _train_apg(cfg: APGConfig, checkpoint: str | dict) -> dict:
    from elmp.geometry.sdf import pack_scenes
    from elmp.policy.checkpoint import Checkpoint, init_record, load_checkpoint, load_policy
    from elmp.policy.observation import stack_statics
    from elmp.policy.presets import get_preset
    from elmp.policy.rollout import target_matrices
    from elmp.training.bc import amp_context, validate, validation_problems
    from elmp.training.distributed import average_gradients, data_parallel, setup
    from elmp.training.recorder import Recorder

    if cfg.threads:
        from elmp.runtime import set_threads

        set_threads(cfg.threads)
    d = setup(cfg.device)
    device = cfg.device if not str(cfg.device).startswith("cuda") or d.world == 1 else f"cuda:{d.local_rank}"
    resuming = cfg.resume and os.path.exists(cfg.out)
    src = load_checkpoint(cfg.out if resuming else checkpoint, map_location=device) if (
        resuming or isinstance(checkpoint, str)) else checkpoint  # fmt: skip
    policy = load_policy(src, device=device)
    net, builder = policy.net, policy.builder
    net.train()
    opt = torch.optim.Adam(net.parameters(), lr=cfg.lr)
    step, best = 0, -1.0
    if resuming:
        if src.get("stage") != "apg":
            raise InputError(f"{cfg.out} is not an APG checkpoint; pass a new --out", "out")
        opt.load_state_dict(src["optimizer"])
        step, best = int(src["step"]), float(src.get("metrics", {}).get("best_val_success", -1.0))
        if src.get("rng") is not None:
            torch.set_rng_state(src["rng"])
    init_info = src.get("init", init_record(src)) if resuming else init_record(src)
    ddp, sync = data_parallel(net, d, device)
    preset = get_preset(cfg.preset)
    bs = cfg.batch_size or preset.apg_batch_size
    stream = ProblemStream(cfg)
    amp, scaler = amp_context(cfg.amp, device)
    clearance = None
    if cfg.clearance or cfg.teacher:
        from elmp.policy.config import ClearanceConfig

        clearance = ClearanceConfig()
    follow = bool(cfg.clearance)
    vcfg = cfg
    if cfg.val_envs is None:
        from dataclasses import replace

        vcfg = replace(cfg, val_envs=cfg.envs)
    val_set = validation_problems(vcfg) if d.main and cfg.val_n > 0 else []
    model = builder.model

    def payload(metrics: dict) -> dict:
        return Checkpoint(
            stage="apg", step=step, network=net.cfg.to_dict(), preset=src.get("preset", cfg.preset),
            observation=src["observation"], tool_points=src.get("tool_points", True), config=_cfg_dict(cfg),
            normalisation=src["normalisation"], model=net.state_dict(), optimizer=opt.state_dict(),
            rng=torch.get_rng_state(), robot=src.get("robot", "panda"),
            metrics=dict(metrics, best_val_success=rec.best if rec is not None else best), init=init_info,
        ).to_dict()  # fmt: skip

    rec = Recorder(cfg.out, cfg.log_dir, step, cfg.max_steps, APG_CSV_FIELDS, "APG", cfg.progress,
                   cfg.checkpoint_every, best) if d.main else None  # fmt: skip
    metrics: dict = {}
    try:
        while step < cfg.max_steps:
            t0 = time.perf_counter()
            problems = stream.batch(step, bs, d.rank, d.world)
            rng = np.random.default_rng([cfg.seed, step, d.rank])
            st = stack_statics([builder.statics(p, rng) for p in problems], device=device)
            scenes = pack_scenes([p.scene for p in problems], dtype=model.dtype, device=device)
            q0 = torch.as_tensor(np.stack([p.start for p in problems]), dtype=model.dtype, device=device)
            lr = cfg.lr * cfg.lr_decay ** (step / cfg.lr_decay_steps)
            for g in opt.param_groups:
                g["lr"] = lr
            clouds = None
            if clearance is not None and clearance.cloud_points > 0:
                from elmp.policy.clearance import clearance_clouds

                clouds = clearance_clouds(problems, clearance.cloud_points, rng.integers(2**31, size=len(problems)))
            r = apg_rollout(ddp, builder, q0, st, scenes, target_matrices(problems, model.dtype, device), cfg.horizon,
                            cfg.weights, cfg.checkpoint_steps, amp, clearance, clouds, follow)  # fmt: skip
            if scaler is None and not torch.isfinite(r.loss):
                raise InputError(f"the loss became {float(r.loss)} at iteration {step}: the problems or the learning "
                                 "rate (--lr) is bad; the last good checkpoint is kept", "finetune")  # fmt: skip
            opt.zero_grad(set_to_none=True)
            if scaler is not None:  # fp16: scale the loss, unscale before clipping
                scaler.scale(r.loss).backward()
                scaler.unscale_(opt)
            else:
                r.loss.backward()
            if sync:
                average_gradients(net, d)
            gn = torch.nn.utils.clip_grad_norm_(net.parameters(), cfg.grad_clip)
            if scaler is not None:
                scaler.step(opt)
                scaler.update()
            else:
                opt.step()
            step += 1
            if not d.main:
                continue
            row = {"step": step, "loss": float(r.loss.detach()), "lr": lr, "grad_norm": float(gn),
                   **{k: float(v.detach()) for k, v in r.terms.items()},
                   "position_error": float(r.position_error.mean()),
                   "rotation_error_deg": float(r.rotation_error_deg.mean()),
                   "collision_fraction": float(r.collided.float().mean()),
                   "s_per_iteration": time.perf_counter() - t0, "peak_rss_mb": _peak_rss_mb()}  # fmt: skip
            last = step == cfg.max_steps
            if cfg.val_n > 0 and (step % cfg.val_every == 0 or last):
                metrics = validate(
                    net, builder, val_set, cfg.val_steps, seed=cfg.val_seed, clearance=clearance if follow else None
                )
                net.train()
                row.update(metrics)
                rec.validated(metrics, payload)
                best = rec.best
            info = f"target {row['position_error'] * 100:.1f} cm  col {row['collision_fraction']:.0%}  " \
                   f"{row['s_per_iteration']:.1f} s/it"  # fmt: skip
            rec.step(step, row, last, payload, metrics, info)
    finally:
        if rec is not None:
            rec.close()
    out = payload(metrics)
    d.barrier()
    d.close()
    return out


def _cfg_dict(cfg: APGConfig) -> dict:
    d = asdict(cfg)
    d["envs"] = list(cfg.envs)
    return d
