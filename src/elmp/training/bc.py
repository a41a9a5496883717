"""Behaviour-cloning pre-training: ``train_bc(cfg) -> checkpoint`` and ``elmp train-bc``.

Each step takes a batch of (trajectory k, step t) from an expert file, builds the observations
in torch from the per-problem constants (``ExpertDataset.bank``) and FK at q_t — the same code
APG and evaluation use —, and minimises the paper's BC loss (:func:`elmp.training.losses.bc_loss`)
with Adam, exponential learning-rate decay and gradient-norm clipping.

Every ``val_every`` steps rank 0 rolls the policy out in closed loop on a small held-out problem
set (seeds from ``val_seed``, a range the expert data never uses) and logs success (reached
within 1 cm / 15° and collision-free under the sphere model). Logs: ``<log_dir>/metrics.csv``
and TensorBoard (when installed). Checkpoints (``cfg.out``, and ``<out stem>.best.pt`` for the
best validation success) hold everything to resume exactly: rerunning the same command continues
from the last checkpoint with the same batches as an uninterrupted run.
"""

from __future__ import annotations

import dataclasses
import math
import os
import time
from contextlib import nullcontext
from dataclasses import asdict

import numpy as np
import torch

from elmp.errors import InputError
from elmp.training.config import AMP_MODES, BCConfig, check_amp  # noqa: F401  (their home)
from elmp.training.recorder import Recorder

CSV_FIELDS = (
    "step", "epoch", "loss", "action", "fk", "label_action", "label_fk", "label_clearance", "grad_norm", "lr",
    "samples_per_s", "val_success", "val_reached", "val_collision", "val_position_error",
)  # fmt: skip


def amp_context(mode: str, device: str):
    dev = torch.device(device).type
    if mode == "auto":
        mode = "bf16" if dev == "cuda" and torch.cuda.is_bf16_supported() else "none"
    if mode == "none":
        return nullcontext(), None
    dtype = torch.bfloat16 if mode == "bf16" else torch.float16
    scaler = torch.amp.GradScaler(dev) if mode == "fp16" else None
    return torch.autocast(dev, dtype=dtype), scaler


def validation_problems(cfg) -> list:
    if cfg.val_problems:
        from elmp.problems.io import load_problems

        return list(load_problems(cfg.val_problems).problems)[: cfg.val_n]
    from elmp.problems.sampling import sample_problems

    per = [cfg.val_n // len(cfg.val_envs) + (i < cfg.val_n % len(cfg.val_envs)) for i in range(len(cfg.val_envs))]
    out = []
    for i, (env, n) in enumerate(zip(cfg.val_envs, per)):
        if n:
            out += sample_problems(env, n, seed=cfg.val_seed + i)
    return out


def validate(net, builder, problems, max_steps: int, seed: int = 0, checker: str = "mesh", clearance=None) -> dict:
    """Closed-loop rollouts on ``problems``: success = reached (1 cm, 15°) and collision-free.
    ``checker``: ``"mesh"`` (default: the continuous mesh check of the
    verification, environment and self) or ``"spheres"`` (the training sphere model: faster,
    but over-conservative at the wrist, so it understates success); ``clearance``: the rollouts'
    clearance projection (:mod:`elmp.policy.clearance`; None: the network alone)."""
    from elmp.policy.rollout import rollout, sphere_collisions

    r = rollout(net, builder, problems, max_steps=max_steps, seed=seed, clearance=clearance)
    if checker == "mesh":
        from elmp.verification.collision import check_trajectory

        col = np.array([not check_trajectory(p, c).free for p, c in zip(problems, r.configurations)])
    elif checker == "spheres":
        col = sphere_collisions(builder.model, problems, r.configurations)
    else:
        raise InputError(f"unknown checker {checker!r}; use mesh or spheres", "checker")
    return {
        "val_success": float(np.mean(r.reached & ~col)),
        "val_reached": float(np.mean(r.reached)),
        "val_collision": float(np.mean(col)),
        "val_position_error": float(np.median(r.position_error)),
    }


def trajectory_steps(n_traj: int, T1: int, n_steps: int, seed: int, step: int, device="cpu"):
    """Which waypoints a trajectory batch trains on: -> (rows (n_traj·n_steps,), t (same)) —
    the batch row of each sample and its step index in [0, T1). All steps when n_steps == T1,
    else a random subset per trajectory drawn from (seed, step), so a resumed run draws the same."""
    rows = torch.arange(n_traj).repeat_interleave(n_steps)
    if n_steps >= T1:
        t = torch.arange(T1).repeat(n_traj)
    else:
        g = torch.Generator().manual_seed(seed * 1_000_003 + step)
        t = torch.rand(n_traj, T1, generator=g).argsort(1)[:, :n_steps].reshape(-1)
    return rows.to(device), t.to(device)


def _add_label_loss(losses, cfg, step, model, policy, amp, lab) -> dict:
    """``losses`` (or None) plus the teacher-label term: the network's step at the labelled states
    ``lab`` (:class:`~elmp.training.distill.LabelTensors`) regressed onto the teacher's (the BC
    loss with the label as the next waypoint)."""
    from elmp.training.losses import bc_loss, clearance_loss

    j = lab.batch(cfg.labels_batch, cfg.seed, step)
    uniq, rows = torch.unique(lab.problem[j], return_inverse=True)
    q, y = lab.q[j], lab.y[j]
    with amp:
        ctx = policy.context({name: v[uniq] for name, v in lab.bank.items()})
        delta = policy.step(q, model.frames(q), ctx, rows)
    w = None if lab.weight is None else lab.weight[j]
    tool_spheres = lab.bank["tool_spheres"][uniq][rows]
    lb = bc_loss(model, q, delta.float(), y, tool_spheres, cfg.lambda_action, cfg.lambda_fk, w)
    term = cfg.label_weight * lb["loss"]
    out = {"action": lb["action"], "fk": lb["fk"]} if losses is None else dict(losses)
    out["label_action"], out["label_fk"] = lb["action"], lb["fk"]
    if cfg.label_clearance > 0:
        cl = clearance_loss(model, q + delta.float(), y, lab.scenes.index(lab.problem[j]), tool_spheres,
                            cfg.label_clearance_margin, w)  # fmt: skip
        out["label_clearance"] = cl
        term = term + cfg.label_clearance * cl
    out["loss"] = term if losses is None else losses["loss"] + term
    return out


def expert_robot(path: str) -> str:
    """The robot an expert file was planned for (its ``robot`` attribute; files written before
    robots were data are the Panda's)."""
    import h5py

    try:
        with h5py.File(path, "r") as f:
            r = f.attrs.get("robot", "panda")
    except OSError:
        return "panda"  # (the dataset reports an unreadable file itself)
    return r.decode() if isinstance(r, bytes) else str(r)


def train_bc(cfg: BCConfig) -> dict:
    """Train (or resume) a policy by behaviour cloning, for the robot the expert data was planned
    for; returns the final checkpoint dict."""
    from elmp.robot.description import use_robot

    if not os.path.exists(cfg.data):
        raise InputError(f"expert data {cfg.data} does not exist", "data")
    with use_robot(expert_robot(cfg.data)):
        return _train_bc(cfg)


def _size_differences(theirs, mine) -> str:
    """The sizes two NetworkConfigs of one kind differ in: ``"kp_hidden: 64 there, 128 here, ..."``."""
    out = []
    for a, b in ((theirs, mine), (theirs.options, mine.options)):
        if a is None or b is None:
            continue
        for f in dataclasses.fields(a):
            x, y = getattr(a, f.name), getattr(b, f.name)
            if f.name != "options" and x != y:
                out.append(f"{f.name}: {x} there, {y} here")
    return "; ".join(out)


def _train_bc(cfg: BCConfig) -> dict:
    from elmp.data.dataset import ExpertDataset
    from elmp.policy.checkpoint import Checkpoint, init_record, load_checkpoint, normalisation
    from elmp.policy.config import network_kind, override_network
    from elmp.policy.local import widen_state, widens
    from elmp.policy.networks import NetworkConfig, Policy, build_network, set_action_scale
    from elmp.policy.presets import get_preset
    from elmp.robot.description import robot_ref
    from elmp.robot.model import RobotModel
    from elmp.training.distributed import EpochSampler, average_gradients, data_parallel, setup
    from elmp.training.losses import bc_loss

    if not os.path.exists(cfg.data):
        raise InputError(f"expert data {cfg.data} does not exist", "data")
    if cfg.threads:
        from elmp.runtime import set_threads

        set_threads(cfg.threads)
    d = setup(cfg.device)
    device = cfg.device if not str(cfg.device).startswith("cuda") or d.world == 1 else f"cuda:{d.local_rank}"
    preset = get_preset(cfg.preset)
    net_cfg = dataclasses.replace(preset.network(cfg.kind), goal_q=bool(cfg.goal_q))
    init_ck = load_checkpoint(cfg.init, map_location=device) if cfg.init else None
    init_cfg = NetworkConfig.from_dict(init_ck["network"]) if init_ck is not None and init_ck.get("network") else None
    if init_cfg is not None and init_cfg.kind == net_cfg.kind and init_cfg.goal_q == net_cfg.goal_q:
        net_cfg = init_cfg  # --init: its sizes, unless --network changes them
    if cfg.exact_clearance:  # (BCConfig allows it for the local kind only)
        net_cfg = net_cfg.with_options(exact_clearance=True)
    net_cfg = override_network(net_cfg, cfg.network)
    model = RobotModel(dtype=torch.float32, device=device)
    tool_points = network_kind(cfg.kind).tool_points
    ds = ExpertDataset(cfg.data, preset.observation, seed=cfg.data_seed, tool_points=tool_points, model=model,
                       limit=cfg.data_limit, goal_q=net_cfg.goal_q)  # fmt: skip
    builder = ds.builder
    from elmp.problems.seeds import check_training_ids

    check_training_ids(ds.problem_ids, f"expert data {cfg.data}")
    if d.main:
        bank = ds.bank(progress=cfg.progress)
    d.barrier()
    if not d.main:
        bank = ds.bank()
    bank = {k: v.to(device) for k, v in bank.items() if k != "goal_q"}
    traj = torch.as_tensor(ds.trajectories, dtype=torch.float32, device=device)  # (K,T,dof)
    if net_cfg.goal_q:  # the expert's last waypoint is the problem's goal configuration
        bank["goal_q"] = traj[:, -1].clone()

    torch.manual_seed(cfg.seed)
    net = build_network(net_cfg, builder).to(device)
    policy = Policy(net, builder)
    set_action_scale(net, np.diff(ds.trajectories, axis=1))
    if cfg.train_only:  # (frozen parameters get no gradient, so Adam leaves them)
        names = [n for n, _ in net.named_parameters()]
        for prefix in cfg.train_only:
            if not any(n.startswith(prefix) for n in names):
                raise InputError(f"{prefix!r} starts no parameter name of this network (e.g. {names[0]!r}, "
                                 f"{names[-1]!r})", "train_only")  # fmt: skip
        for n, p in net.named_parameters():
            p.requires_grad_(n.startswith(cfg.train_only))
    opt = torch.optim.Adam(net.parameters(), lr=cfg.lr)
    step, best = 0, -1.0
    # the lineage (policy.checkpoint.lineage): what this run started from, and what that started from
    init_info = None if init_ck is None else init_record(init_ck)
    if cfg.resume and os.path.exists(cfg.out):
        ck = load_checkpoint(cfg.out, map_location=device)
        if ck.get("stage") != "bc" or NetworkConfig.from_dict(ck["network"]) != net_cfg:
            raise InputError(f"{cfg.out} holds another run (stage/network differ); pass a new --out", "out")
        net.load_state_dict(ck["model"])
        opt.load_state_dict(ck["optimizer"])
        step, best = int(ck["step"]), float(ck.get("metrics", {}).get("best_val_success", -1.0))
        torch.set_rng_state(ck["rng"])
        init_info = ck.get("init")
    elif cfg.init:
        ck = init_ck
        if ck.get("robot", "panda") != robot_ref(model.robot):
            raise InputError(f"{cfg.init} is a policy of robot {ck.get('robot', 'panda')!r}; the expert data "
                             f"{cfg.data} is {robot_ref(model.robot)!r}'s", "init")  # fmt: skip
        theirs = ck.get("network") or {}
        widen = init_cfg is not None and widens(init_cfg, net_cfg)
        mine = net.state_dict()
        # sizes that hold no weights (the local kind's token count, neighbours) may differ
        same_shapes = set(mine) == set(ck["model"]) and all(ck["model"][k].shape == v.shape for k, v in mine.items())
        same_kind = theirs.get("kind") == net_cfg.kind and theirs.get("goal_q", False) == net_cfg.goal_q
        resized = bool(theirs) and same_kind and same_shapes
        if not theirs or (init_cfg != net_cfg and not widen and not resized):
            sizes = _size_differences(init_cfg, net_cfg) if same_kind else ""
            raise InputError(
                f"{cfg.init} holds a {theirs.get('kind')} network (goal_q={theirs.get('goal_q', False)}, preset "
                f"{ck.get('preset')}), not the {net_cfg.kind} network (goal_q={net_cfg.goal_q}, preset {preset.name}) "
                "this run builds; match --kind / --goal-q / --preset" +
                (f", and its sizes ({sizes}) with --network KEY=VALUE" if sizes else ""), "init",
            )  # fmt: skip
        net.load_state_dict(widen_state(ck["model"], net) if widen else ck["model"])
    ddp, sync = data_parallel(net, d, device)

    by_traj = network_kind(net_cfg.kind).context  # whole trajectories per step
    T1 = ds.T - 1
    if by_traj:  # batches of whole trajectories: each problem encoded once per step
        bs = cfg.batch_size or preset.bc_traj_batch_size
        n_items, what = ds.K, "trajectories"
        t_steps = min(int(cfg.traj_steps or T1), T1)
    else:
        bs = cfg.batch_size or preset.bc_batch_size
        n_items, what = len(ds), "samples"
    if n_items // d.world < bs:
        raise InputError(f"{n_items} {what} do not fill one batch of {bs} on {d.world} rank(s)", "batch_size")
    lab = None
    if cfg.labels:  # teacher-student rounds: the aggregated on-policy labels
        from elmp.training.distill import Labels

        lab = Labels(cfg.labels).tensors(builder, device, cfg.label_focus, scenes=cfg.label_clearance > 0)
    sampler = EpochSampler(n_items, bs, cfg.seed, d.rank, d.world)
    total = cfg.max_steps if cfg.max_steps is not None else math.ceil(cfg.epochs * sampler.batches_per_epoch)
    amp, scaler = amp_context(cfg.amp, device)
    val_set = validation_problems(cfg) if d.main and cfg.val_n > 0 else []
    per_step = bs * (t_steps if by_traj else 1)  # samples per rank and step

    def payload(metrics: dict) -> dict:
        return Checkpoint(
            stage="bc", step=step, epoch=step / sampler.batches_per_epoch, network=net_cfg.to_dict(),
            preset=preset.name, observation=asdict(preset.observation), tool_points=tool_points,
            config=asdict(cfg), normalisation=normalisation(model, net), model=net.state_dict(),
            optimizer=opt.state_dict(), rng=torch.get_rng_state(), robot=robot_ref(model.robot),
            metrics=dict(metrics, best_val_success=rec.best if rec is not None else best),
            data={"path": os.path.abspath(cfg.data), "trajectories": ds.K, "samples": len(ds), "limit": ds.limit},
            init=init_info,
        ).to_dict()  # fmt: skip

    rec = Recorder(cfg.out, cfg.log_dir, step, total, CSV_FIELDS, "BC", cfg.progress, cfg.checkpoint_every, best) \
        if d.main else None  # fmt: skip
    metrics: dict = {}
    t_last, n_last = time.perf_counter(), 0
    try:
        while step < total:
            epoch, idx = sampler.batch(step)
            idx = idx.to(device)
            lr = cfg.lr * cfg.lr_decay ** (step / cfg.lr_decay_steps)
            for g in opt.param_groups:
                g["lr"] = lr
            losses = None
            if cfg.expert_weight > 0:
                if by_traj:
                    rows, t = trajectory_steps(len(idx), T1, t_steps, cfg.seed, step, device)
                    k = idx[rows]
                    q, q_next = traj[k, t], traj[k, t + 1]
                    with amp:
                        ctx = policy.context({name: v[idx] for name, v in bank.items()})
                        delta = policy.step(q, model.frames(q), ctx, rows)
                    tool_spheres = bank["tool_spheres"][k]
                else:
                    k, t = idx // T1, idx % T1
                    q, q_next = traj[k, t], traj[k, t + 1]
                    st = {name: v[k] for name, v in bank.items()}
                    with amp:
                        obs = builder.build(q, model.frames(q), st)
                        delta = ddp(obs)
                    tool_spheres = st["tool_spheres"]
                losses = bc_loss(model, q, delta.float(), q_next, tool_spheres, cfg.lambda_action, cfg.lambda_fk)
                losses["loss"] = cfg.expert_weight * losses["loss"]
            if lab is not None:
                losses = _add_label_loss(losses, cfg, step, model, policy, amp, lab)
            if scaler is None and not torch.isfinite(losses["loss"]):
                raise InputError(f"the loss became {float(losses['loss'])} at step {step}: the data or the learning "
                                 "rate (--lr) is bad; the last good checkpoint is kept", "train-bc")  # fmt: skip
            opt.zero_grad(set_to_none=True)
            if scaler is not None:
                scaler.scale(losses["loss"]).backward()
                scaler.unscale_(opt)
            else:
                losses["loss"].backward()
            if sync:  # (after unscale_: averaging is linear)
                average_gradients(net, d)
            gn = torch.nn.utils.clip_grad_norm_(net.parameters(), cfg.grad_clip)
            if scaler is not None:
                scaler.step(opt)
                scaler.update()
            else:
                opt.step()
            step += 1
            n_last += per_step * d.world
            if not d.main:
                continue
            row = {"step": step, "epoch": round(step / sampler.batches_per_epoch, 4), "lr": lr,
                   **{k_: float(v.detach()) for k_, v in losses.items()}, "grad_norm": float(gn)}  # fmt: skip
            last = step == total
            if cfg.val_n > 0 and (step % cfg.val_every == 0 or last):
                metrics = validate(net, builder, val_set, cfg.val_steps, seed=cfg.val_seed)
                row.update(metrics)
                rec.validated(metrics, payload)
                best = rec.best
            if step % 50 == 0 or last:
                now = time.perf_counter()
                row["samples_per_s"] = n_last / (now - t_last)
                t_last, n_last = now, 0
            info = f"loss {row['loss']:.4f}"
            if "samples_per_s" in row:
                info += f"  {row['samples_per_s']:.0f} samples/s"
            rec.step(step, row, last, payload, metrics, info)
    finally:
        if rec is not None:
            rec.close()
    out = payload(metrics)
    d.barrier()
    d.close()
    return out
