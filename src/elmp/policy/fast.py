"""The ``local`` network's step in float32 numpy, for rollouts on the CPU without gradient.

A planning rollout steps one problem (or a few) at a time: at batch 1 the network's step is some
sixty small tensor operations, and PyTorch's per-operation dispatch (~15 µs each) costs ten times
the arithmetic. :class:`NumpyStep` runs the same arithmetic as
:meth:`elmp.policy.local.LocalPolicyNet.step` on numpy arrays copied from the network's weights
when it is built: the result agrees with the tensor step to float32 rounding (the matrix products
sum in another order; tested to 1e-5 rad), never bitwise.

Only inference: no gradient, the CPU, the ``local`` kind without ``exact_clearance`` (:func:`supports`
says which networks qualify; every other case keeps the tensor step). The weights are copied at
construction, so a network trained after it was built needs a new one (the rollout builds one per
call).
"""

from __future__ import annotations

import numpy as np
import torch
from torch import nn

from elmp.geometry.compiled import _NJ


@_NJ
def _gather(kp, rad, txyz, tfeat, clear_w, k):
    """kp (K,3), rad (K,), tokens txyz (S,3) with features tfeat (S,H) -> (K,H) the max over each
    keypoint's k nearest tokens of ``tfeat + clear · clear_w`` (clear = |token − kp| − r), and
    (K,) the smallest such clearance: the gather of :meth:`LocalPolicyNet.step` for one row."""
    K, S, H = kp.shape[0], txyz.shape[0], tfeat.shape[1]
    out = np.empty((K, H), np.float32)
    cmin = np.empty(K, np.float32)
    best_d = np.empty(k, np.float32)
    best_j = np.empty(k, np.int64)
    d_all = np.empty(S, np.float32)
    tx, ty, tz = txyz[:, 0].copy(), txyz[:, 1].copy(), txyz[:, 2].copy()
    for i in range(K):
        kx, ky, kz = kp[i, 0], kp[i, 1], kp[i, 2]
        for j in range(S):  # (a branch-free loop: vectorised)
            d_all[j] = (tx[j] - kx) ** 2 + (ty[j] - ky) ** 2 + (tz[j] - kz) ** 2
        n = 0
        for j in range(S):
            d = d_all[j]
            if n < k:
                n += 1
                m = n - 1
            elif d < best_d[k - 1]:
                m = k - 1
            else:
                continue
            while m > 0 and best_d[m - 1] > d:  # insertion into the sorted k best
                best_d[m] = best_d[m - 1]
                best_j[m] = best_j[m - 1]
                m -= 1
            best_d[m] = d
            best_j[m] = j
        for h in range(H):
            out[i, h] = -np.inf
        c_lo = np.inf
        for m in range(n):
            j = best_j[m]
            dx, dy, dz = txyz[j, 0] - kp[i, 0], txyz[j, 1] - kp[i, 1], txyz[j, 2] - kp[i, 2]
            c = np.float32(np.sqrt(max(dx * dx + dy * dy + dz * dz, np.float32(1e-12)))) - rad[i]
            c_lo = min(c_lo, c)
            for h in range(H):
                v = tfeat[j, h] + c * clear_w[h]
                if v > out[i, h]:
                    out[i, h] = v
        cmin[i] = c_lo
    return out, cmin


@_NJ
def _keypoint_features(F, kp_frame, kp_centres, kp_radius, tcp, tool_tcp, txyz, tfeat, clear_w, xyz_w, kp_embed, k):
    """One row's keypoint block of :meth:`LocalPolicyNet.step` before its ``kp_out`` layers: the
    keypoints placed by the frames F (nF,4,4) float32 (the sphere centres ``kp_centres`` (Ka,3) in
    the frames ``kp_frame``, then the tool points ``tool_tcp`` (Kt,3) in the TCP frame, radius 0)
    -> (K,H) the :func:`_gather` of their k nearest tokens less ``xyz_w``-projected keypoint plus
    its embedding, and (K,) the nearest clearance."""
    Ka, Kt = kp_centres.shape[0], tool_tcp.shape[0]
    K = Ka + Kt
    kp = np.empty((K, 3), np.float32)
    rad = np.zeros(K, np.float32)
    for i in range(K):
        if i < Ka:
            T = F[kp_frame[i]]
            x, y, z = kp_centres[i, 0], kp_centres[i, 1], kp_centres[i, 2]
            rad[i] = kp_radius[i]
        else:
            T = F[tcp]
            x, y, z = tool_tcp[i - Ka, 0], tool_tcp[i - Ka, 1], tool_tcp[i - Ka, 2]
        for a in range(3):
            kp[i, a] = T[a, 0] * x + T[a, 1] * y + T[a, 2] * z + T[a, 3]
    h, cmin = _gather(kp, rad, txyz, tfeat, clear_w, k)
    H = h.shape[1]
    for i in range(K):
        for c in range(H):
            h[i, c] = (
                h[i, c] - (kp[i, 0] * xyz_w[0, c] + kp[i, 1] * xyz_w[1, c] + kp[i, 2] * xyz_w[2, c]) + kp_embed[i, c]
            )
    return h, cmin


@_NJ
def _group_norm(x, G, eps, w, b):
    """GroupNorm of x (N, C) float32 over G groups of consecutive channels (biased variance, as
    torch's), then the affine ``w``, ``b``; one compiled call instead of nine array operations."""
    N, C = x.shape
    n = C // G
    out = np.empty_like(x)
    for i in range(N):
        for g in range(G):
            mean = 0.0
            for c in range(g * n, (g + 1) * n):
                mean += x[i, c]
            mean /= n
            var = 0.0
            for c in range(g * n, (g + 1) * n):
                var += (x[i, c] - mean) ** 2
            inv = 1.0 / np.sqrt(var / n + eps)
            for c in range(g * n, (g + 1) * n):
                out[i, c] = np.float32((x[i, c] - mean) * inv) * w[c] + b[c]
    return out


def _leaky(x: np.ndarray, slope: float) -> np.ndarray:
    return np.maximum(x, slope * x) if 0 <= slope <= 1 else np.where(x > 0, x, slope * x)


def sequential(module: nn.Module):
    """An ``nn.Sequential`` of Linear, GroupNorm and LeakyReLU layers (what
    :func:`elmp.policy.pointnet2.mlp` builds) -> a function of a float32 array (..., C_in) with
    the module's arithmetic in numpy. Other layers raise TypeError (the caller keeps the tensors)."""
    ops = []
    for m in module.modules():
        if isinstance(m, nn.Sequential):
            continue
        if isinstance(m, nn.Linear):
            w = m.weight.detach().cpu().float().numpy()
            b = None if m.bias is None else m.bias.detach().cpu().float().numpy().copy()
            # (in, out) both ways: a single row multiplies fastest by the (out, in) rows (BLAS
            # gemv, no packing), several rows by the (in, out) matrix (measured: reports/speed)
            ops.append(("linear", np.ascontiguousarray(w.T), np.asfortranarray(w.T), b))
        elif isinstance(m, nn.GroupNorm):
            if not m.affine:
                raise TypeError("GroupNorm without affine weights")
            ops.append(("group", m.num_groups, float(m.eps), m.weight.detach().cpu().float().numpy().copy(),
                        m.bias.detach().cpu().float().numpy().copy()))  # fmt: skip
        elif isinstance(m, nn.LeakyReLU):
            ops.append(("leaky", float(m.negative_slope)))
        else:
            raise TypeError(f"no numpy form of {type(m).__name__}")

    def run(x: np.ndarray) -> np.ndarray:
        for op in ops:
            if op[0] == "linear":
                x = x @ (op[2] if x.size == x.shape[-1] else op[1])
                if op[3] is not None:
                    x += op[3]
            elif op[0] == "group":
                _, G, eps, gw, gb = op
                shape = x.shape
                x = _group_norm(np.ascontiguousarray(x, dtype=np.float32).reshape(-1, shape[-1]), G, eps, gw, gb)
                x = x.reshape(shape)
            else:
                x = _leaky(x, op[1])
        return x.astype(np.float32, copy=False)

    return run


def supports(net) -> bool:
    """Whether ``net`` (possibly wrapped in ``.module``) has a numpy step: the ``local`` kind
    without ``exact_clearance``, float32, on the CPU."""
    from elmp.policy.local import LocalPolicyNet

    net = getattr(net, "module", net)
    return (
        isinstance(net, LocalPolicyNet)
        and not net.opts.exact_clearance
        and net.kp_radius.device.type == "cpu"
        and net.kp_radius.dtype == torch.float32
    )


class NumpyStep:
    """:meth:`LocalPolicyNet.step` of ``policy`` (a :class:`~elmp.policy.networks.Policy` whose
    network :func:`supports`) on the context ``ctx`` of :meth:`Policy.context`, in numpy.

    ``step(q, frames)``: q (B, dof), frames (B, F, 4, 4) = FK(q), numpy or CPU tensors, one row
    per context row -> Δq (B, dof) float32 numpy."""

    def __init__(self, policy, ctx: dict):
        net = getattr(policy.net, "module", policy.net)
        if not supports(net):
            raise TypeError("NumpyStep needs a float32 local network without exact_clearance on the CPU")

        def a(t):
            return t.detach().cpu().float().numpy().copy()

        self.net = net
        self.kp_frame = net.kp_frame.cpu().numpy().astype(np.int64)
        self.kp_centres = a(net.kp_centres)  # (Ka, 3)
        self.kp_radius = a(net.kp_radius)  # (Ka,)
        self.tcp = int(net.tcp_index)
        self.n_tool = int(net.n_tool_kp)
        self.k = int(net.opts.neighbours)
        self.clear_w = a(net.clear_w)
        self.xyz_w = a(net.xyz_proj.weight).T.copy()  # (3, H), no bias
        self.kp_embed = a(net.kp_embed)
        self.kp_out = sequential(net.kp_out)
        self.q_encoder = sequential(net.q_encoder)
        self.pose_encoder = sequential(net.pose_encoder)
        self.decoder = sequential(net.decoder)
        self.action_scale = a(net.action_scale)
        self.goal_q = bool(net.cfg.goal_q)
        b = policy.builder
        self.lo, self.span = a(b._lo), a(b._span)
        self.token_xyz = a(ctx["token_xyz"])  # (R, S, 3)
        self.token_feat = a(ctx["token_feat"])  # (R, S, H)
        self.scene_feat = a(ctx["scene_feat"])
        self.tool_feat = a(ctx["tool_feat"])
        self.tool_tcp = np.ascontiguousarray(a(ctx["tool_tcp"])[:, : self.n_tool])
        self.has_tool = a(ctx["has_tool"])
        self.pose = a(ctx["pose"])
        self.goal_norm = a(ctx["goal_norm"]) if self.goal_q else None

    def __call__(self, q, frames) -> np.ndarray:
        q = np.asarray(q, dtype=np.float32)
        F = np.ascontiguousarray(frames, dtype=np.float32)
        B = q.shape[0]
        K = len(self.kp_radius) + self.n_tool
        h = np.empty((B, K, self.kp_embed.shape[1]), np.float32)
        clear_min = np.empty((B, K, 1), np.float32)
        for b in range(B):
            h[b], clear_min[b, :, 0] = _keypoint_features(
                F[b], self.kp_frame, self.kp_centres, self.kp_radius, self.tcp, self.tool_tcp[b], self.token_xyz[b],
                self.token_feat[b], self.clear_w, self.xyz_w, self.kp_embed, self.k)  # fmt: skip
        Tt = F[:, self.tcp]
        f = self.kp_out(h)  # (B, K, C)
        if self.n_tool:
            mask = np.ones((B, K, 1), np.float32)
            mask[:, -self.n_tool :] = self.has_tool[:, None, None]
            f, clear_min = f * mask, clear_min * mask
        qn = (2 * (q - self.lo) / self.span - 1).astype(np.float32)
        if self.goal_q:
            qn = np.concatenate([qn, self.goal_norm, self.goal_norm - qn], -1)
        R_err = Tt[:, :3, :3].transpose(0, 2, 1) @ self.pose[:, 3:].reshape(B, 3, 3)
        tcp_err = np.concatenate([self.pose[:, :3] - Tt[:, :3, 3], R_err.reshape(B, 9)], -1)
        x = np.concatenate([
            f.reshape(B, -1), clear_min.reshape(B, -1), self.scene_feat, self.tool_feat,
            self.q_encoder(qn), self.pose_encoder(np.concatenate([self.pose, tcp_err], -1)),
        ], -1)  # fmt: skip
        return self.decoder(x.astype(np.float32, copy=False)) * self.action_scale


__all__ = ["NumpyStep", "sequential", "supports"]
