"""The ``local`` policy network: encode what never moves once per problem, per step only what q moves.

PointNet++ over the whole observation cloud (kinds ``elmp``, ``mpinets``, ``bbox``) re-derives,
at every step, features of a scene that does not change during a trajectory, and re-derives from
points a robot pose that q and FK state exactly. This network splits the work:

*Once per problem* (:meth:`LocalPolicyNet.context`; per rollout, per BC trajectory):

- **scene tokens**: a set abstraction on the scene cloud alone, centred on its first
  ``n_tokens`` points (the scene segment is kept in farthest-point order, so these are a
  farthest-point sample) → token positions ``(B,S,3)`` and features; the features go through the
  first (linear) layer of the per-neighbour MLP here, once, instead of at every gather;
- a global scene feature (max over tokens), the tool (a PointNet over its points in the TCP frame,
  plus its bounding box), the target pose.

*Per step* (:meth:`LocalPolicyNet.step`, differentiable in q):

- **keypoints** placed by FK: the centres of the moving robot collision spheres and the first
  ``n_tool_keypoints`` tool points (FPS order, TCP frame → world);
- each keypoint gathers its ``neighbours`` nearest scene tokens (indices found without
  gradient; flattened index_select, so the backward is an index-add and never materialises an
  expanded tensor), with the relative position and the clearance ``|rel| − r`` (one linear
  layer, whose token terms are precomputed per problem) → max over the neighbours → a small
  per-keypoint feature, plus its nearest clearance;
- with ``exact_clearance``, each keypoint also finds its nearest point of the raw scene cloud
  (the tokens are a farthest-point sample some centimetres apart; contact is decided at the
  millimetre) among the Voronoi cells of its nearest tokens (:func:`token_cells`, once per
  problem; a whole-cloud search costs ~5x more per BC step) and adds a linear map of
  ``[|rel| − r, rel / |rel|]`` to its feature after the max over the neighbours (before the
  nonlinearity); the map starts at zero, so a network trained without it can be widened
  (:func:`widen_state`) and starts from exactly the same actions;
- the keypoint features are concatenated in their fixed order (the decoder knows which link is
  near what), with encodings of ``[q, q_goal, q_goal − q]`` and of the target pose and the
  current TCP error → MLP decoder (GroupNorm) → Δq × ``action_scale``;
- with ``jacobian_head``, each keypoint also gives a push ``F_k`` in the world frame — a linear
  map of its feature, or with ``push_hidden`` > 0 an MLP of that width on the keypoint block's
  hidden layer, times ``push_scale`` — and the step adds ``Σ_k J_k(q)ᵀ F_k``, the joint motion of
  those pushes through the analytic Jacobian of the keypoint (``z_j · ((p_k − o_j) × F_k)`` for a
  revolute joint ``j`` that moves it). The clearance projection's correction has exactly this
  form (the gradient of ``Σ relu(m − d_k)²`` is ``Σ_k J_kᵀ`` times the keypoint's surface
  normal), so the head has to learn only a local function of what each keypoint sees, not the
  products with the arm's Jacobian that a decoder over concatenated features must approximate.
  Its last layer starts at zero (a network trained without it widens to the same actions,
  :func:`widen_state`). The push sums over every keypoint, so one optimiser step on the head
  moves the arm far more than one on the decoder (whose output is × ``action_scale``);
  ``push_scale`` evens that out. With ``push_normal`` (and ``exact_clearance``), the MLP also
  reads the keypoint's exact clearance to its nearest raw scene point (in units of
  :data:`~elmp.policy.config.CLEARANCE_UNIT`, capped at ``CLEARANCE_CAP``) and gives a fourth output,
  a length along the keypoint's outward normal from that point: the projection's own direction,
  so the head needs to learn only how far.
- with ``lookahead``, the step looks where it goes: at ``q' = q + Δq`` (the decoder's and the
  head's step) it places the keypoints again by FK, finds each one's exact clearance and outward
  normal there, and adds ``Σ_k J_k(q')ᵀ (ℓ_k n'_k)``, with the length ``ℓ_k`` a small MLP of the
  keypoint's learned embedding and its clearance at ``q'`` (× ``push_scale``; its last layer starts
  at zero, so it widens onto a network without it; with ``lookahead_target`` it also reads the TCP's
  distance to the target at ``q'``, in metres capped at 1, as the projection's margin tapers near
  the target). The clearance projection the network is
  distilled from corrects ``q'``, not ``q``: after a step of 0.1 rad the tool is 5–15 cm from where
  the keypoints at ``q`` saw the scene. It costs a second FK and nearest-point search per step
  (the numpy step has it too); with ``lookahead_steps`` = n it is applied n times, each at the
  configuration the last one proposed (the same weights).

The input is still a point cloud (a depth camera's cloud works as in ``deploy``), the tool enters
as points, and the whole step is differentiable in q (APG): keypoints come from FK, and the
relative positions carry the gradient.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import nn

from elmp.policy.config import CLEARANCE_CAP, CLEARANCE_UNIT
from elmp.policy.pointnet2 import SetAbstraction, max_pool, mlp


def nearest_tokens(keys: torch.Tensor, tokens: torch.Tensor, k: int) -> torch.Tensor:
    """keys (B,K,3), tokens (B,S,3) -> indices (B,K,k) of each key's k nearest tokens (no grad)."""
    with torch.no_grad():
        d = torch.cdist(keys.detach(), tokens.detach())
        return d.topk(min(k, tokens.shape[1]), dim=-1, largest=False).indices


def flat_gather(x: torch.Tensor, idx: torch.Tensor, rows: torch.Tensor | None = None) -> torch.Tensor:
    """x (R,S,C), idx (B,...) long into S, rows (B,) long into R (default arange(B)) ->
    (B,...,C) = x[rows[b], idx[b, ...]], by one index_select on the flattened ``x`` (its backward
    is an index-add of the output's size, not a scatter into an expanded copy of ``x``)."""
    R, S, C = x.shape
    B = idx.shape[0]
    if rows is None:
        rows = torch.arange(B, device=idx.device)
    flat = (idx + (rows * S).view(B, *([1] * (idx.dim() - 1)))).reshape(-1)
    return x.reshape(R * S, C).index_select(0, flat).reshape(*idx.shape, C)


def token_cells(points: torch.Tensor, n_tokens: int) -> torch.Tensor:
    """points (R,N,3) whose first ``n_tokens`` are the tokens -> (R,S,M) long: the points of each
    token's Voronoi cell (the points nearer to it than to any other token), padded with the
    token's own index (a token is a point of its own cell). Once per problem (no grad)."""
    with torch.no_grad():
        R, N, _ = points.shape
        S = min(int(n_tokens), N)
        owner = torch.cdist(points, points[:, :S]).argmin(-1)  # (R,N)
        owner[:, :S] = torch.arange(S, device=points.device)  # ties: a token owns itself
        order = torch.argsort(owner * N + torch.arange(N, device=points.device), dim=-1)  # by cell, stable
        cell = owner.gather(1, order)
        counts = torch.zeros(R, S, dtype=torch.long, device=points.device)
        counts.scatter_add_(1, owner, torch.ones_like(owner))
        starts = torch.cumsum(counts, 1) - counts
        rank = torch.arange(N, device=points.device)[None] - starts.gather(1, cell)
        M = int(counts.max())
        out = torch.arange(S, device=points.device).expand(R, S).clone()[..., None].repeat(1, 1, M)
        out[torch.arange(R, device=points.device)[:, None].expand(R, N), cell, rank] = order
        return out


def nearest_points(keys: torch.Tensor, points: torch.Tensor, cells: torch.Tensor, token_idx: torch.Tensor,
                   rows: torch.Tensor | None = None) -> torch.Tensor:  # fmt: skip
    """keys (B,K,3), points (R,N,3), cells (R,S,M) from :func:`token_cells`, token_idx (B,K,k)
    each key's k nearest tokens, rows (B,) into R -> (B,K) index of each key's nearest point among
    the cells of its k nearest tokens (no grad). That is the nearest point of the whole cloud
    unless it lies in the cell of a farther token, which needs the key to be farther from it
    than from k tokens (tested against a whole-cloud search on benchmark scenes, k = 4: 249 of 250
    keypoints within 3 cm of the cloud exact, the other 2.5 mm off; 99.4 % within 10 cm)."""
    with torch.no_grad():
        B, K, k = token_idx.shape
        R, N, _ = points.shape
        rows = torch.arange(B, device=keys.device) if rows is None else rows
        cand = flat_gather(cells, token_idx, rows).reshape(B, K, -1)  # (B,K,k·M) into N
        # coordinates gathered plane by plane: a (…,3) difference-square-sum is ~5x slower
        planes = points.detach().reshape(R * N, 3).t().to(keys.dtype)
        xyz = planes.index_select(1, (cand + (rows * N).view(B, 1, 1)).reshape(-1)).reshape(3, B, K, -1)
        kd = keys.detach()
        d = (xyz[0] - kd[..., 0, None]).square() + (xyz[1] - kd[..., 1, None]).square() + \
            (xyz[2] - kd[..., 2, None]).square()  # fmt: skip
        return cand.gather(2, d.argmin(-1)[..., None])[..., 0]


#: the look-ahead head's sizes: a per-keypoint embedding, and the hidden width of its length MLP
LOOK_EMBED, LOOK_HIDDEN = 8, 32

#: the options that only add zero-initialised weights: a network without them widens to one with them
WIDENING_OPTIONS = {"exact_clearance": "exact_proj.", "jacobian_head": "push.", "lookahead": "look"}

#: the sizes of an option's new weights, free to be chosen when a network widens to it
WIDENING_SIZES = {
    "jacobian_head": ("push_hidden", "push_scale", "push_normal"),
    "lookahead": ("lookahead_target", "lookahead_steps"),
}


def widens(theirs, mine) -> bool:
    """Whether NetworkConfig ``mine`` is ``theirs`` with some of :data:`WIDENING_OPTIONS` turned on
    (with any sizes of :data:`WIDENING_SIZES` for the options turned on) and/or more tool keypoints
    (``n_tool_keypoints``: the new ones enter with zero weights, :func:`widen_state`)."""
    if theirs.kind != "local" or mine.kind != "local":
        return False
    a, b = theirs.options, mine.options
    on = {k: True for k in WIDENING_OPTIONS if getattr(b, k) and not getattr(a, k)}
    sizes = {s: getattr(b, s) for k in on for s in WIDENING_SIZES.get(k, ())}
    if b.n_tool_keypoints > a.n_tool_keypoints:
        sizes["n_tool_keypoints"] = b.n_tool_keypoints
    return bool(on or sizes) and theirs.with_options(**on, **sizes) == mine


def _more_tool_keypoints(state: dict, net: nn.Module) -> dict:
    """``state`` of a ``local`` network with fewer tool keypoints than ``net`` -> the same network
    with ``net``'s: the new keypoints (appended after the old tool keypoints) get a zero embedding
    and zero decoder columns for their feature and clearance, so the actions do not change (the
    decoder's input is ``[features (K·C), clearances (K), rest]``: the new columns go at the end of
    each of the first two blocks). A Jacobian head sees them at once: widen before training it."""
    old_k = int(state["kp_embed"].shape[0])
    extra = net.n_kp - old_k
    if extra <= 0:
        return state
    C = int(net.opts.kp_out)
    out = dict(state)
    out["kp_embed"] = torch.cat([state["kp_embed"], state["kp_embed"].new_zeros(extra, state["kp_embed"].shape[1])])
    key = "decoder.0.0.weight"  # the decoder's first Linear (mlp's first layer)
    assert isinstance(net.decoder[0][0], nn.Linear)
    w = state[key]
    z = w.new_zeros
    out[key] = torch.cat([w[:, : old_k * C], z(w.shape[0], extra * C), w[:, old_k * C : old_k * (C + 1)],
                          z(w.shape[0], extra), w[:, old_k * (C + 1) :]], 1)  # fmt: skip
    return out


def widen_state(state: dict, net: nn.Module) -> dict:
    """A state dict of a ``local`` network without some of :data:`WIDENING_OPTIONS` (or with fewer
    tool keypoints) -> one for ``net`` (which has them): their zero initial weights are added,
    nothing else may differ."""
    state = _more_tool_keypoints(state, net)
    own = net.state_dict()
    missing = [k for k in own if k not in state]
    extra = [k for k in state if k not in own]
    bad = [k for k in own if k in state and state[k].shape != own[k].shape]
    if extra or bad or any(not k.startswith(tuple(WIDENING_OPTIONS.values())) for k in missing):
        raise ValueError(f"not a widening: missing {missing}, unexpected {extra}, reshaped {bad}")
    return {**state, **{k: own[k] for k in missing}}


def joint_map(robot, kp_frame: torch.Tensor, tcp_index: int, n_tool_kp: int) -> dict[str, torch.Tensor]:
    """What the Jacobian head needs of ``robot`` (a RobotDescription): its actuated frames ``frame``
    (A,), their local joint axes ``axis`` (A,3), ``revolute`` (A,) float, ``joint`` (A, dof) one-hot
    of the joint that drives each, and ``moves`` (K, A) float: whether frame ``a`` is the frame of
    keypoint ``k`` (``kp_frame``, then ``n_tool_kp`` tool keypoints on the TCP frame) or one of its
    ancestors."""
    from elmp.robot.description import PRISMATIC, REVOLUTE

    act = [i for i, j in enumerate(robot.joint_index) if j >= 0 and robot.joint_type[i] in (REVOLUTE, PRISMATIC)]
    frames = [int(f) for f in kp_frame.tolist()] + [int(tcp_index)] * int(n_tool_kp)
    moves = torch.zeros(len(frames), len(act))
    for k, f in enumerate(frames):
        while f >= 0:
            if f in act:
                moves[k, act.index(f)] = 1.0
            f = robot.parent[f]
    joint = torch.zeros(len(act), robot.dof)
    joint[torch.arange(len(act)), torch.tensor([robot.joint_index[i] for i in act], dtype=torch.long)] = 1.0
    return {
        "frame": torch.tensor(act, dtype=torch.long),
        "axis": torch.tensor(np.asarray(robot.axis, dtype=np.float32)[act]),
        "revolute": torch.tensor([float(robot.joint_type[i] == REVOLUTE) for i in act]),
        "joint": joint,
        "moves": moves,
    }


def jacobian_transpose(frames: torch.Tensor, points: torch.Tensor, forces: torch.Tensor, jm: dict) -> torch.Tensor:
    """frames (B,F,4,4) = FK(q), points (B,K,3) world, forces (B,K,3) world, ``jm`` from
    :func:`joint_map` -> (B, dof) ``Σ_k J_k(q)ᵀ F_k``: per actuated frame ``a`` with world axis
    ``z_a`` through ``o_a``, ``z_a · Σ_k moves_ka (p_k − o_a) × F_k`` (revolute) or
    ``z_a · Σ_k moves_ka F_k`` (prismatic), summed into the joint that drives it."""
    T = frames[:, jm["frame"]]  # (B,A,4,4)
    z = (T[..., :3, :3] @ jm["axis"].to(frames.dtype)[None, :, :, None])[..., 0]  # (B,A,3)
    o = T[..., :3, 3]
    m = jm["moves"].to(frames.dtype)  # (K,A)
    r = points[:, :, None] - o[:, None]  # (B,K,A,3)
    moment = torch.linalg.cross(r, forces[:, :, None].expand_as(r), dim=-1)  # (B,K,A,3)
    rev = jm["revolute"].to(frames.dtype)[None, None, :, None]
    lever = (rev * moment + (1 - rev) * forces[:, :, None]) * m[None, :, :, None]  # (B,K,A,3)
    tau = (lever.sum(1) * z).sum(-1)  # (B,A)
    return tau @ jm["joint"].to(frames.dtype)


class LocalPolicyNet(nn.Module):
    """See the module docstring. ``model`` is the :class:`elmp.robot.model.RobotModel` whose
    spheres give the keypoints (their link frames and radii are buffers, not weights)."""

    #: APG keeps each step's activations (no recompute in the backward): they are small (keypoint
    #: features, not a whole cloud per step), so the recompute would cost time and save little memory
    checkpoint_steps = False

    @classmethod
    def build(cls, cfg, builder) -> LocalPolicyNet:
        """The network for observations of ``builder`` (an ObservationBuilder)."""
        return cls(cfg, builder.model, builder.obs.n_tool)

    def __init__(self, cfg, model, n_tool: int):
        super().__init__()
        self.cfg = cfg
        moving = ~model.static_spheres
        t = {"dtype": torch.float32, "device": "cpu"}
        self.register_buffer("kp_centres", model.sphere_centres[moving].to(**t), persistent=False)
        self.register_buffer("kp_frame", model.sphere_frame[moving].clone(), persistent=False)
        self.register_buffer("kp_radius", model.sphere_radii[moving].to(**t), persistent=False)
        self.tcp_index = int(model.tcp_index)
        o = self.opts = cfg.options  # LocalOptions
        self.n_tool_kp = min(int(o.n_tool_keypoints), int(n_tool))
        self.n_kp = int(moving.sum()) + self.n_tool_kp
        H, C = int(o.kp_hidden), int(o.kp_out)
        self.tokens = SetAbstraction(o.n_tokens, o.token_radius, o.token_k, 0, o.token_channels)
        tc = o.token_channels[-1]
        # the per-neighbour layer  W_f f_token + W_x (x_token − x_key) + w_c clearance  is linear:
        # the token terms are computed once per problem, W_x x_key once per keypoint and step
        self.token_proj = nn.Linear(tc, H)
        self.xyz_proj = nn.Linear(3, H, bias=False)
        self.clear_w = nn.Parameter(torch.randn(H) * 0.5)
        self.kp_embed = nn.Parameter(torch.zeros(self.n_kp, H))  # which keypoint (link / tool point)
        if o.exact_clearance:
            self.exact_proj = nn.Linear(4, H)
            nn.init.zeros_(self.exact_proj.weight)
            nn.init.zeros_(self.exact_proj.bias)
        self.kp_out = nn.Sequential(nn.LeakyReLU(0.01), nn.Linear(H, C), nn.LeakyReLU(0.01))
        if o.jacobian_head:
            P = int(o.push_hidden)
            # linear on the keypoint's feature (C), or an MLP on the block's hidden layer (H, before
            # kp_out's activation, which the MLP repeats); the last layer starts at zero either way
            n = int(o.push_normal)  # (the normal push also reads the keypoint's exact clearance, and gives a length)
            self.push = nn.Linear(C, 3) if P == 0 else nn.Sequential(
                nn.LeakyReLU(0.01), nn.Linear(H + n, P), nn.LeakyReLU(0.01), nn.Linear(P, 3 + n))  # fmt: skip
            last = self.push if P == 0 else self.push[-1]
            nn.init.zeros_(last.weight)
            nn.init.zeros_(last.bias)
            jm = joint_map(model.robot, self.kp_frame, self.tcp_index, self.n_tool_kp)
            for name, v in jm.items():
                self.register_buffer(f"jm_{name}", v, persistent=False)
        if o.lookahead:
            #: the FK of the look-ahead (the robot model is not a submodule: its tensors are not weights)
            object.__setattr__(self, "_fk", model.frames)
            self.look_embed = nn.Parameter(torch.zeros(self.n_kp, LOOK_EMBED))
            n_in = LOOK_EMBED + 1 + int(o.lookahead_target)
            self.look = nn.Sequential(nn.Linear(n_in, LOOK_HIDDEN), nn.LeakyReLU(0.01),
                                      nn.Linear(LOOK_HIDDEN, 1))  # fmt: skip
            nn.init.zeros_(self.look[-1].weight)
            nn.init.zeros_(self.look[-1].bias)
        self.tool_encoder = mlp([3, *cfg.tool_encoder])
        dof = cfg.dof
        self.q_encoder = mlp([dof * (3 if cfg.goal_q else 1), *cfg.q_encoder])
        self.pose_encoder = mlp([12 + 12, *cfg.pose_encoder])
        width = self.n_kp * (C + 1) + tc + cfg.tool_encoder[-1] + 7 + cfg.q_encoder[-1] + cfg.pose_encoder[-1]
        self.decoder = nn.Sequential(mlp([width, *cfg.decoder], norm="group"), nn.Linear(cfg.decoder[-1], dof))
        self.register_buffer("action_scale", torch.full((dof,), 0.05))

    # ------------------------------------------------------------------ once per problem
    def context(self, st: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        """Stacked statics (B,...) -> the per-problem context: token xyz (B,S,3), projected token
        features (B,S,H), scene / tool features; the statics' own fields ride along."""
        scene = st["scene"].to(self.kp_radius.dtype)
        S = min(int(self.opts.n_tokens), scene.shape[1])
        centres = torch.arange(S, device=scene.device)
        txyz, tfeat = self.tokens(scene, None, centres)
        tool = st["tool_tcp"].to(scene.dtype)
        has = st["has_tool"].to(scene.dtype)[:, None]
        tool_f = max_pool(self.tool_encoder(tool), 1) * has
        out = dict(st)
        out.update(
            token_xyz=txyz,
            token_feat=self.token_proj(tfeat) + self.xyz_proj(txyz),
            scene_feat=max_pool(tfeat, 1),
            tool_feat=torch.cat([tool_f, st["tool_box"].to(scene.dtype)], -1),
        )
        if self.opts.exact_clearance:
            out["cells"] = token_cells(scene, S)
        return out

    # ------------------------------------------------------------------ per step
    def keypoints(self, frames: torch.Tensor, ctx: dict) -> tuple[torch.Tensor, torch.Tensor]:
        """frames (B,F,4,4) -> keypoint world positions (B,K,3), radii (B,K) (tool points: 0;
        without a tool they sit at the TCP and their features are zeroed in :meth:`step`)."""
        T = frames[:, self.kp_frame]
        arm = (T[..., :3, :3] @ self.kp_centres[None, :, :, None].to(frames.dtype))[..., 0] + T[..., :3, 3]
        B = frames.shape[0]
        r = self.kp_radius.to(frames.dtype).expand(B, -1)
        if not self.n_tool_kp:
            return arm, r
        Tt = frames[:, self.tcp_index]
        tool = ctx["tool_tcp"][:, : self.n_tool_kp].to(frames.dtype)
        tool_w = tool @ Tt[:, :3, :3].transpose(1, 2) + Tt[:, None, :3, 3]
        return torch.cat([arm, tool_w], 1), torch.cat([r, r.new_zeros(B, self.n_tool_kp)], 1)

    def step(self, q: torch.Tensor, frames: torch.Tensor, ctx: dict, q_norm: torch.Tensor,
             rows: torch.Tensor | None = None) -> torch.Tensor:  # fmt: skip
        """q (B,dof), frames = FK(q), ctx from :meth:`context` (R rows), q_norm (B,dof) (q in
        [−1,1]), ``rows`` (B,) the context row of each sample (default: row b for sample b; BC
        steps many waypoints of few problems) -> Δq (B,dof) radians."""
        dt = frames.dtype
        B = q.shape[0]
        pick = (lambda v: v) if rows is None else (lambda v: v.index_select(0, rows))
        kp, rad = self.keypoints(frames, {"tool_tcp": pick(ctx["tool_tcp"])})
        txyz = ctx["token_xyz"].to(dt)
        idx = self._neighbours(kp, txyz, rows)
        nxyz = flat_gather(txyz, idx, rows)  # (B,K,k,3)
        rel = nxyz - kp[:, :, None]
        clear = rel.square().sum(-1, keepdim=True).clamp_min(1e-12).sqrt() - rad[:, :, None, None]
        h = flat_gather(ctx["token_feat"].to(dt), idx, rows) + clear * self.clear_w.to(dt)  # (B,K,k,H)
        # max over the neighbours, then the keypoint's own term (constant over them)
        h = max_pool(h, 2) - self.xyz_proj(kp) + self.kp_embed.to(dt)  # (B,K,H)
        if self.opts.exact_clearance:
            exact, rel_n, dist = self._nearest(kp, rad, idx, ctx, rows)
            h = h + self.exact_proj(torch.cat([exact, rel_n / dist], -1))
            outward = -rel_n / dist
        f = self.kp_out(h)  # (B,K,C)
        mask = None
        if self.n_tool_kp:
            has = pick(ctx["has_tool"]).to(dt)
            mask = torch.ones(B, self.n_kp, 1, dtype=dt, device=q.device)
            mask[:, -self.n_tool_kp :] = has[:, None, None]
            f, clear_min = f * mask, clear.amin(2) * mask
        else:
            clear_min = clear.amin(2)
        push = None
        if self.opts.jacobian_head:
            if self.opts.push_normal:
                unit = (exact / CLEARANCE_UNIT).clamp(max=CLEARANCE_CAP)
                forces = self.push(torch.cat([h, unit], -1)) * float(self.opts.push_scale)  # (B,K,4)
                forces = forces[..., :3] + forces[..., 3:] * outward
            else:
                forces = self.push(f if self.opts.push_hidden == 0 else h) * float(self.opts.push_scale)  # (B,K,3)
            forces = forces if mask is None else forces * mask  # none on an absent tool
            push = jacobian_transpose(frames, kp, forces, self._joint_map())
        qn = q_norm
        if self.cfg.goal_q:
            gn = pick(ctx["goal_norm"]).to(dt)
            qn = torch.cat([qn, gn, gn - qn], -1)
        pose = pick(ctx["pose"]).to(dt)
        Tt = frames[:, self.tcp_index]
        R_err = Tt[:, :3, :3].transpose(1, 2) @ pose[:, 3:].reshape(B, 3, 3)
        tcp_err = torch.cat([pose[:, :3] - Tt[:, :3, 3], R_err.reshape(B, 9)], -1)
        parts = [
            f.flatten(1), clear_min.flatten(1), pick(ctx["scene_feat"]).to(dt), pick(ctx["tool_feat"]).to(dt),
            self.q_encoder(qn), self.pose_encoder(torch.cat([pose, tcp_err], -1)),
        ]  # fmt: skip
        out = self.decoder(torch.cat(parts, -1)) * self.action_scale
        out = out if push is None else out + push
        if self.opts.lookahead:  # (lookahead_steps times, each where the last one landed)
            for _ in range(int(self.opts.lookahead_steps)):
                out = out + self._look(q + out, ctx, rows, pick, mask)
        return out

    def _joint_map(self) -> dict[str, torch.Tensor]:
        """The Jacobian head's :func:`joint_map`, from its buffers (so it follows ``.to()``)."""
        return {k: getattr(self, f"jm_{k}") for k in ("frame", "axis", "revolute", "joint", "moves")}

    def _neighbours(self, kp: torch.Tensor, txyz: torch.Tensor, rows) -> torch.Tensor:
        """Each keypoint's ``neighbours`` nearest tokens (B,K,k) among its row's token positions."""
        return nearest_tokens(kp, txyz if rows is None else txyz.index_select(0, rows), self.opts.neighbours)

    def _nearest(self, kp: torch.Tensor, rad: torch.Tensor, idx: torch.Tensor, ctx: dict, rows):
        """Keypoints ``kp`` (B,K,3) with radii ``rad`` (B,K) and nearest tokens ``idx`` -> each one's
        exact clearance to its nearest raw scene point (B,K,1), the offset to that point (B,K,3) and
        its length (B,K,1)."""
        scene = ctx["scene"].to(kp.dtype)
        near = flat_gather(scene, nearest_points(kp, scene, ctx["cells"], idx, rows)[..., None], rows)[:, :, 0]
        rel = near - kp
        dist = rel.square().sum(-1, keepdim=True).clamp_min(1e-12).sqrt()
        return dist - rad[..., None], rel, dist

    def _look(self, q2: torch.Tensor, ctx: dict, rows, pick, mask) -> torch.Tensor:
        """The look-ahead push at the proposed configuration ``q2`` (B,dof): ``Σ_k J_k(q2)ᵀ (ℓ_k n_k)``
        with ``n_k`` the outward normal from keypoint k's nearest raw scene point at ``q2`` and
        ``ℓ_k`` the look MLP of its embedding and exact clearance there (in CLEARANCE_UNITs)."""
        frames = self._fk(q2).to(q2.dtype)
        dt = frames.dtype
        kp, rad = self.keypoints(frames, {"tool_tcp": pick(ctx["tool_tcp"])})
        idx = self._neighbours(kp, ctx["token_xyz"].to(dt), rows)
        exact, rel, dist = self._nearest(kp, rad, idx, ctx, rows)
        unit = (exact / CLEARANCE_UNIT).clamp(max=CLEARANCE_CAP)
        emb = self.look_embed.to(dt).expand(kp.shape[0], -1, -1)
        parts = [emb, unit]
        if self.opts.lookahead_target:  # (the projection's margin tapers to 0 near the target)
            tgt = pick(ctx["pose"]).to(dt)[:, :3]
            reach = (frames[:, self.tcp_index, :3, 3] - tgt).norm(dim=-1, keepdim=True).clamp(max=1.0)
            parts.append(reach[:, None].expand(-1, kp.shape[1], -1))
        length = self.look(torch.cat(parts, -1)) * float(self.opts.push_scale)  # (B,K,1)
        forces = length * (-rel / dist)
        forces = forces if mask is None else forces * mask
        return jacobian_transpose(frames, kp, forces, self._joint_map())
