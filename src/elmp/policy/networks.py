"""The policy networks: ELMP, MπNets-style and bounding-box-tool, one module with three kinds.

All map an observation (see :mod:`elmp.policy.observation`) to a joint increment Δq (B, 7) in
radians:

- ``elmp``: PointNet++ (SA1, SA2, global SA3) over the segmented cloud → ``feature``; q-MLP → 64;
  pose-MLP → 64; concatenation → MLP decoder (GroupNorm) → Δq;
- ``mpinets``: the same without the pose encoder (the target only as points, as MπNets);
- ``bbox``: as ``elmp`` plus a tool encoder on the tool's bounding box (has-tool flag, centre,
  half extents in the TCP frame), used with an observation without tool points.

With ``goal_q`` (any kind) the q-encoder also sees the goal configuration: ``[q, q_goal,
q_goal − q]`` normalised to [−1, 1] — the problem's goal configuration, or the collision-free
analytic IK solution of the target pose nearest the start (:func:`elmp.policy.observation.goal_configuration`);
the target then enters as points, pose and goal configuration. Not in the paper: it turns the
hardest part of pose-conditioned imitation (learning IK from few demonstrations) into a lookup.

Per-point input features are the class one-hot (robot+tool / scene / target). The decoder's raw
output is multiplied by ``action_scale`` (per-joint standard deviation of expert increments,
a buffer saved with the weights), so the last layer works at unit scale.
"""

from __future__ import annotations

import weakref
from dataclasses import dataclass, field

import numpy as np
import torch
from torch import nn

from elmp.policy.config import KINDS, NETWORK_KINDS, POINTNET_KINDS, NetworkConfig, SAConfig  # noqa: F401  (re-exported)
from elmp.policy.pointnet2 import GlobalSetAbstraction, SetAbstraction, mlp, prefix_centres

N_CLASSES = 3


class PolicyNet(nn.Module):
    @classmethod
    def build(cls, cfg: NetworkConfig, builder) -> PolicyNet:
        """The network for observations of ``builder`` (an ObservationBuilder)."""
        return cls(cfg, builder.segments)

    def __init__(self, cfg: NetworkConfig, segments: tuple[int, int, int]):
        """``segments``: (n_robot, n_scene, n_target) of the observation the net will see."""
        super().__init__()
        if cfg.kind not in POINTNET_KINDS:
            raise ValueError(f"network kind {cfg.kind!r} is not a PointNet++ kind; build it with build_network")
        self.cfg, self.segments = cfg, tuple(int(s) for s in segments)
        o = cfg.options  # PointNetOptions
        c1, counts1 = prefix_centres(self.segments, o.sa1.n_centres)
        c2, _ = prefix_centres(counts1, o.sa2.n_centres)
        self.register_buffer("centres1", c1, persistent=False)
        self.register_buffer("centres2", c2, persistent=False)
        self.sa1 = SetAbstraction(o.sa1.n_centres, o.sa1.radius, o.sa1.k, N_CLASSES, o.sa1.channels)
        self.sa2 = SetAbstraction(o.sa2.n_centres, o.sa2.radius, o.sa2.k, o.sa1.channels[-1], o.sa2.channels)
        self.sa3 = GlobalSetAbstraction(o.sa2.channels[-1], o.sa3)
        self.q_encoder = mlp([cfg.dof * (3 if cfg.goal_q else 1), *cfg.q_encoder])
        width = o.sa3[-1] + cfg.q_encoder[-1]
        self.pose_encoder = mlp([12, *cfg.pose_encoder]) if cfg.kind in ("elmp", "bbox") else None
        if self.pose_encoder is not None:
            width += cfg.pose_encoder[-1]
        self.tool_encoder = mlp([7, *cfg.tool_encoder]) if cfg.kind == "bbox" else None
        if self.tool_encoder is not None:
            width += cfg.tool_encoder[-1]
        self.decoder = nn.Sequential(mlp([width, *cfg.decoder], norm="group"), nn.Linear(cfg.decoder[-1], cfg.dof))
        self.register_buffer("action_scale", torch.full((cfg.dof,), 0.05))

    def encode_points(self, points: torch.Tensor) -> torch.Tensor:
        """points (B,N,4) xyz+class -> (B, sa3[-1])."""
        xyz = points[..., :3]
        onehot = nn.functional.one_hot(points[..., 3].round().long(), N_CLASSES).to(xyz.dtype)
        xyz1, f1 = self.sa1(xyz, onehot, self.centres1)
        xyz2, f2 = self.sa2(xyz1, f1, self.centres2)
        return self.sa3(xyz2, f2)

    def forward(self, obs: dict[str, torch.Tensor]) -> torch.Tensor:
        """obs: points (B,N,4), q_norm (B,7), pose (B,12), tool_box (B,7), goal_norm (B,7) (with
        ``goal_q``) -> Δq (B,7) radians."""
        qn = obs["q_norm"]
        if self.cfg.goal_q:
            qn = torch.cat([qn, obs["goal_norm"], obs["goal_norm"] - qn], -1)
        parts = [self.encode_points(obs["points"]), self.q_encoder(qn)]
        if self.pose_encoder is not None:
            parts.append(self.pose_encoder(obs["pose"]))
        if self.tool_encoder is not None:
            parts.append(self.tool_encoder(obs["tool_box"]))
        return self.decoder(torch.cat(parts, -1)) * self.action_scale


def count_parameters(net: nn.Module) -> int:
    return sum(p.numel() for p in net.parameters())


def flops_per_step(cfg: NetworkConfig) -> dict[str, int]:
    """Multiply-add FLOPs (2 per MAC) of one forward at batch 1, by stage (dense layers only;
    ball query and gathers are counted separately as ``ball_query`` distance evaluations × 8)."""

    def dense(chans, rows):
        return 2 * rows * sum(a * b for a, b in zip(chans[:-1], chans[1:]))

    s1, s2, s3 = cfg.options.sa1, cfg.options.sa2, cfg.options.sa3
    out = {
        "sa1": dense([3 + N_CLASSES, *s1.channels], s1.n_centres * s1.k),
        "sa2": dense([3 + s1.channels[-1], *s2.channels], s2.n_centres * s2.k),
        "sa3": dense([3 + s2.channels[-1], *s3], s2.n_centres),
        "q_encoder": dense([cfg.dof * (3 if cfg.goal_q else 1), *cfg.q_encoder], 1),
    }
    width = s3[-1] + cfg.q_encoder[-1]
    if cfg.kind in ("elmp", "bbox"):
        out["pose_encoder"] = dense([12, *cfg.pose_encoder], 1)
        width += cfg.pose_encoder[-1]
    if cfg.kind == "bbox":
        out["tool_encoder"] = dense([7, *cfg.tool_encoder], 1)
        width += cfg.tool_encoder[-1]
    out["decoder"] = dense([width, *cfg.decoder, cfg.dof], 1)
    out["total"] = sum(out.values())
    return out


def ball_query_cost(cfg: NetworkConfig, n_points: int) -> int:
    """Distance evaluations × 8 FLOPs of the two ball queries (the non-dense part)."""
    o = cfg.options
    return 8 * (o.sa1.n_centres * n_points + o.sa2.n_centres * o.sa1.n_centres)


def build_network(cfg: NetworkConfig, builder) -> nn.Module:
    """The network of ``cfg.kind`` (:data:`~elmp.policy.config.NETWORK_KINDS`) for observations of
    ``builder`` (an ObservationBuilder)."""
    import importlib

    if cfg.kind not in NETWORK_KINDS:
        raise ValueError(f"network kind {cfg.kind!r}; known: {KINDS}")
    kind = NETWORK_KINDS[cfg.kind]
    return getattr(importlib.import_module(kind.module), kind.cls).build(cfg, builder)


@dataclass
class Policy:
    """A network with the observation it expects: the one policy step that rollout, APG, deploy,
    BC and the benchmarks share.

    ``ctx = policy.context(statics)`` once per problem (stacked statics, see
    :func:`elmp.policy.observation.stack_statics`), then ``Δq = policy.step(q, frames, ctx)`` at
    every step (``frames = model.frames(q)``). Both are differentiable (BC trains the encoder
    through ``context``, APG backpropagates through ``step``). For the PointNet++ kinds the
    context is the statics themselves and a step builds the whole observation cloud; the
    ``local`` kind encodes the scene in ``context`` and steps only what q moves."""

    net: nn.Module
    builder: object  # ObservationBuilder
    extras: dict = field(default_factory=dict)

    @property
    def local(self) -> bool:
        """Whether the network encodes the scene once (``context``) and steps only what q moves."""
        cfg = getattr(getattr(self.net, "module", self.net), "cfg", None)  # (a DDP wrapper holds .module)
        return cfg is not None and NETWORK_KINDS[cfg.kind].context

    @property
    def model(self):
        return self.builder.model

    def context(self, statics: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        if not self.local:
            return statics
        net = getattr(self.net, "module", self.net)
        ctx = net.context(statics)
        if net.cfg.goal_q:
            ctx["goal_norm"] = self.builder.normalise(statics["goal_q"].to(self.model.dtype))
        return ctx

    def step(self, q: torch.Tensor, frames: torch.Tensor, ctx: dict, rows: torch.Tensor | None = None) -> torch.Tensor:
        """q (B,dof), frames (B,F,4,4), ctx (R rows) -> Δq (B,dof); ``rows`` (B,) long: the
        context row of each sample (default: one row per sample)."""
        if self.local:
            net = getattr(self.net, "module", self.net)
            fast = _COMPILED.get(net)
            step = fast if fast is not None and not torch.is_grad_enabled() else net.step
            return step(q, frames, ctx, self.builder.normalise(q), rows)
        st = ctx if rows is None else {k: v.index_select(0, rows) for k, v in ctx.items()}
        return self.net(self.builder.build(q, frames, st))


def compile_policy(net, builder) -> None:
    """Compile the no-gradient path of the policy step — the network's ``step`` (``local`` kind)
    and the FK of its robot model — with ``torch.compile`` (inductor: C++ kernels on the CPU, built
    on first use and cached on disk). Training (with gradient) keeps
    the eager code. The compiled step agrees with the eager one to float rounding (not bitwise:
    fused kernels sum in another order). A first batch size gets a graph of its own, a second one a
    graph with the batch dimension dynamic (so the projection's shrinking batches of live rows
    compile once). A no-op for the PointNet++ kinds' network."""
    builder.model.compile()
    inner = getattr(net, "module", net)
    if NETWORK_KINDS[inner.cfg.kind].context and inner not in _COMPILED:
        _COMPILED[inner] = torch.compile(inner.step)


def is_compiled(net) -> bool:
    """Whether :func:`compile_policy` compiled ``net``'s step."""
    return getattr(net, "module", net) in _COMPILED


#: network -> its compiled ``step`` (kept beside the network, not in it: a copy, a pickle or a
#: saved module never carries compiled code of another instance)
_COMPILED: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def set_action_scale(net: PolicyNet, deltas: np.ndarray) -> None:
    """Per-joint std of expert increments (K, dof) → net.action_scale (floored at 1e-3 rad)."""
    s = np.maximum(np.asarray(deltas, dtype=np.float64).reshape(-1, net.cfg.dof).std(0), 1e-3)
    net.action_scale.copy_(torch.as_tensor(s, dtype=net.action_scale.dtype))
