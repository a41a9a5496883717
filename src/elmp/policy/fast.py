"""The ``local`` network's step in float32 numpy, for rollouts on the CPU without gradient.

A planning rollout steps one problem (or a few) at a time: at batch 1 the network's step is some
sixty small tensor operations, and PyTorch's per-operation dispatch (~15 µs each) costs ten times
the arithmetic. :class:`NumpyStep` runs the same arithmetic as
:meth:`elmp.policy.local.LocalPolicyNet.step` as one compiled (numba) call per row on float32
arrays copied from the network's weights when it is built (:func:`pack_mlps`), the matrix products
through BLAS: the result agrees with the tensor step to float32 rounding (the products sum in
another order; tested to 1e-5 rad), never bitwise.

Only inference: no gradient, the CPU, the ``local`` kind (:func:`supports` says which networks
qualify; every other case keeps the tensor step). The weights are copied at
construction, so a network trained after it was built needs a new one (the rollout builds one per
call).
"""

from __future__ import annotations

import weakref

import numba
import numpy as np

from elmp.geometry.compiled import _NJ
from elmp.policy.config import CLEARANCE_CAP, CLEARANCE_UNIT
from elmp.robot.compiled import _fk

_UNIT, _CAP = np.float32(CLEARANCE_UNIT), np.float32(CLEARANCE_CAP)  # (float32 globals: frozen into the compiled step)


@_NJ
def _knn(kp, txyz, k):
    """kp (K,3), tokens txyz (S,3) -> (K,k) each keypoint's k nearest tokens, nearest first (−1
    past S): the neighbour search of :meth:`LocalPolicyNet._neighbours` for one row."""
    K, S = kp.shape[0], txyz.shape[0]
    nbr = np.full((K, k), -1, np.int64)
    best_d = np.empty(k, np.float32)
    best_j = np.empty(k, np.int64)
    d_all = np.empty(S, np.float32)
    tx, ty, tz = txyz[:, 0].copy(), txyz[:, 1].copy(), txyz[:, 2].copy()
    for i in range(K):
        kx, ky, kz = kp[i, 0], kp[i, 1], kp[i, 2]
        for j in range(S):  # (all distances first, in a branch-free loop)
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
        for m in range(n):
            nbr[i, m] = best_j[m]
    return nbr


@_NJ
def _gather(kp, rad, txyz, tfeat, clear_w, k):
    """kp (K,3), rad (K,), tokens txyz (S,3) with features tfeat (S,H) -> (K,H) the max over each
    keypoint's k nearest tokens (:func:`_knn`) of ``tfeat + clear · clear_w`` (clear = |token − kp| − r),
    (K,) the smallest such clearance, and (K,k) those tokens (−1 past S): the gather of
    :meth:`LocalPolicyNet.step` for one row."""
    K, H = kp.shape[0], tfeat.shape[1]
    nbr = _knn(kp, txyz, k)
    out = np.empty((K, H), np.float32)
    cmin = np.empty(K, np.float32)
    for i in range(K):
        for h in range(H):
            out[i, h] = -np.inf
        c_lo = np.inf
        for m in range(k):
            j = nbr[i, m]
            if j < 0:
                break
            dx, dy, dz = txyz[j, 0] - kp[i, 0], txyz[j, 1] - kp[i, 1], txyz[j, 2] - kp[i, 2]
            c = np.float32(np.sqrt(max(dx * dx + dy * dy + dz * dz, np.float32(1e-12)))) - rad[i]
            c_lo = min(c_lo, c)
            for h in range(H):
                v = tfeat[j, h] + c * clear_w[h]
                if v > out[i, h]:
                    out[i, h] = v
        cmin[i] = c_lo
    return out, cmin, nbr


@_NJ
def _place(F, kp_frame, kp_centres, kp_radius, tcp, tool_tcp):
    """The keypoints of :meth:`LocalPolicyNet.keypoints` placed by the frames F (nF,4,4) float32:
    the sphere centres ``kp_centres`` (Ka,3) in the frames ``kp_frame``, then the tool points
    ``tool_tcp`` (Kt,3) in the TCP frame -> (K,3) world positions, (K,) radii (tool points 0)."""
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
    return kp, rad


@_NJ
def _keypoint_features(F, kp_frame, kp_centres, kp_radius, tcp, tool_tcp, txyz, tfeat, clear_w, xyz_w, kp_embed, k):
    """One row's keypoint block of :meth:`LocalPolicyNet.step` before its ``kp_out`` layers: the
    keypoints placed by the frames F (:func:`_place`) -> (K,H) the :func:`_gather` of their k
    nearest tokens less ``xyz_w``-projected keypoint plus its embedding, (K,) the nearest
    clearance, (K,3) the keypoints, (K,) their radii and (K,k) their nearest tokens."""
    kp, rad = _place(F, kp_frame, kp_centres, kp_radius, tcp, tool_tcp)
    K = kp.shape[0]
    h, cmin, nbr = _gather(kp, rad, txyz, tfeat, clear_w, k)
    H = h.shape[1]
    for i in range(K):
        for c in range(H):
            h[i, c] = (
                h[i, c] - (kp[i, 0] * xyz_w[0, c] + kp[i, 1] * xyz_w[1, c] + kp[i, 2] * xyz_w[2, c]) + kp_embed[i, c]
            )
    return h, cmin, kp, rad, nbr


@_NJ
def _nearest_point(kp, rad, nbr, scene, cells):
    """Each keypoint's nearest point of the scene cloud (N,3) among the cells (S,M)
    (:func:`elmp.policy.local.token_cells`) of its nearest tokens ``nbr`` (K,k) (what
    :meth:`LocalPolicyNet._nearest` finds) -> (K,) the clearance ``d − r``, (K,3) the unit
    direction ``rel / d`` towards that point."""
    K, k = nbr.shape
    M = cells.shape[1]
    ex = np.empty(K, np.float32)
    nrm = np.empty((K, 3), np.float32)
    for i in range(K):
        best, bj = np.inf, 0
        for m in range(k):
            t = nbr[i, m]
            if t < 0:
                continue
            for c in range(M):
                j = cells[t, c]
                d = (scene[j, 0] - kp[i, 0]) ** 2 + (scene[j, 1] - kp[i, 1]) ** 2 + (scene[j, 2] - kp[i, 2]) ** 2
                if d < best:
                    best, bj = d, j
        rx, ry, rz = scene[bj, 0] - kp[i, 0], scene[bj, 1] - kp[i, 1], scene[bj, 2] - kp[i, 2]
        dist = np.float32(np.sqrt(max(rx * rx + ry * ry + rz * rz, np.float32(1e-12))))
        ex[i] = dist - rad[i]
        nrm[i, 0], nrm[i, 1], nrm[i, 2] = rx / dist, ry / dist, rz / dist
    return ex, nrm


@_NJ
def _exact_clearance(kp, rad, nbr, scene, cells, exact_w, exact_b, h):
    """``exact_clearance`` of :meth:`LocalPolicyNet.step` for one row (:func:`_nearest_point`):
    adds ``exact_w [d − r, rel / d] + exact_b`` to ``h`` (K,H) in place -> (K,) the clearance
    ``d − r`` and (K,3) the outward normal ``−rel / d``."""
    ex, nrm = _nearest_point(kp, rad, nbr, scene, cells)
    K, H = h.shape
    for i in range(K):
        e, nx, ny, nz = ex[i], nrm[i, 0], nrm[i, 1], nrm[i, 2]
        for c in range(H):
            h[i, c] += exact_w[c, 0] * e + exact_w[c, 1] * nx + exact_w[c, 2] * ny + exact_w[c, 3] * nz + exact_b[c]
    return ex, -nrm


@_NJ
def _push_forces(h, f, ex, outward, push_h, push_normal, push_scale, push_w, push_b, r0, r1, kinds, ip, fp, w_oi, w_io,
                 woff, vec, voff):  # fmt: skip
    """The Jacobian head's push of every keypoint (K, 3), world frame, × ``push_scale``: a linear
    map of its feature ``f`` (``push_w``, ``push_b``), or with ``push_h`` the MLP stack ``r0 .. r1``
    of the packed arrays on the block's hidden layer ``h`` — with ``push_normal`` on ``[h, ex]``
    (ex the exact clearance, in :data:`~elmp.policy.config.CLEARANCE_UNIT` capped at ``CLEARANCE_CAP``),
    its fourth output a length along ``outward``."""
    if push_h and push_normal:
        K, H = h.shape
        x = np.empty((K, H + 1), np.float32)
        x[:, :H] = h
        for i in range(K):
            x[i, H] = min(ex[i] / _UNIT, _CAP)
        raw = _mlp(x, r0, r1, kinds, ip, fp, w_oi, w_io, woff, vec, voff)
        F = np.empty((K, 3), np.float32)
        for i in range(K):
            for c in range(3):
                F[i, c] = raw[i, c] + raw[i, 3] * outward[i, c]
    elif push_h:
        F = _mlp(h, r0, r1, kinds, ip, fp, w_oi, w_io, woff, vec, voff)
    else:
        F = np.dot(np.ascontiguousarray(f), push_w)
        for i in range(F.shape[0]):
            for c in range(3):
                F[i, c] += push_b[c]
    for i in range(F.shape[0]):
        for c in range(3):
            F[i, c] *= push_scale
    return F


@_NJ
def _jacobian_push(F, kp, forces, keep, jm_frame, jm_axis, jm_rev, jm_joint, jm_moves, out):
    """Adds to ``out`` (dof,) the Jacobian head of :meth:`LocalPolicyNet.step` for one row: each
    keypoint's push ``keep_i · forces_i`` (world frame, :func:`_push_forces`) through the Jacobian
    of its point ``kp_i`` (see :func:`elmp.policy.local.jacobian_transpose`)."""
    K = forces.shape[0]
    A = jm_frame.shape[0]
    z = np.empty((A, 3), np.float32)  # each actuated frame's world axis, through its origin o
    o = np.empty((A, 3), np.float32)
    for a in range(A):
        T = F[jm_frame[a]]
        for r in range(3):
            z[a, r] = T[r, 0] * jm_axis[a, 0] + T[r, 1] * jm_axis[a, 1] + T[r, 2] * jm_axis[a, 2]
            o[a, r] = T[r, 3]
    for i in range(K):
        if keep[i] == 0:
            continue
        fx, fy, fz = forces[i, 0], forces[i, 1], forces[i, 2]
        fx, fy, fz = fx * keep[i], fy * keep[i], fz * keep[i]
        for a in range(A):
            if jm_moves[i, a] == 0:
                continue
            if jm_rev[a] != 0:
                rx, ry, rz = kp[i, 0] - o[a, 0], kp[i, 1] - o[a, 1], kp[i, 2] - o[a, 2]
                lx, ly, lz = ry * fz - rz * fy, rz * fx - rx * fz, rx * fy - ry * fx
            else:
                lx, ly, lz = fx, fy, fz
            out[jm_joint[a]] += z[a, 0] * lx + z[a, 1] * ly + z[a, 2] * lz


@_NJ
def _look_push(q2, kin_origin, kin_parent, kin_jidx, kin_axis, kin_jtype, kp_frame, kp_centres, kp_radius, tcp,
               tool_tcp, keep, txyz, k, scene, cells, look_embed, look_target, pose, push_scale, r0, r1, kinds, ip, fp,
               w_oi, w_io, woff, vec, voff, jm_frame, jm_axis, jm_rev, jm_joint, jm_moves, out):  # fmt: skip
    """Adds to ``out`` (dof,) the look-ahead push of :meth:`LocalPolicyNet._look` at the proposed
    configuration ``q2`` (dof,) for one row: the compiled FK there (float64, as the tensor FK
    without gradient, then float32), the keypoints (:func:`_place`), their nearest tokens
    (:func:`_knn`) and raw scene points (:func:`_nearest_point`), the look MLP (ops ``r0 .. r1``)
    of ``[look_embed_k, clearance in CLEARANCE_UNITs capped, (look_target) the TCP's distance to
    the target capped at 1 m]`` × ``push_scale`` as a length along the outward normal, through the
    Jacobian at ``q2`` (:func:`_jacobian_push`, tool points kept by ``keep``)."""
    F2 = _fk(q2.astype(np.float64), kin_origin, kin_parent, kin_jidx, kin_axis, kin_jtype).astype(np.float32)
    kp, rad = _place(F2, kp_frame, kp_centres, kp_radius, tcp, tool_tcp)
    nbr = _knn(kp, txyz, k)
    ex, nrm = _nearest_point(kp, rad, nbr, scene, cells)
    K, E = look_embed.shape
    x = np.empty((K, E + 1 + int(look_target)), np.float32)
    reach = np.float32(0.0)
    if look_target:
        dx, dy, dz = F2[tcp, 0, 3] - pose[0], F2[tcp, 1, 3] - pose[1], F2[tcp, 2, 3] - pose[2]
        reach = min(np.float32(np.sqrt(dx * dx + dy * dy + dz * dz)), np.float32(1.0))
    for i in range(K):
        for c in range(E):
            x[i, c] = look_embed[i, c]
        x[i, E] = min(ex[i] / _UNIT, _CAP)
        if look_target:
            x[i, E + 1] = reach
    length = _mlp(x, r0, r1, kinds, ip, fp, w_oi, w_io, woff, vec, voff)  # (K, 1)
    forces = np.empty((K, 3), np.float32)
    for i in range(K):
        ell = length[i, 0] * push_scale
        for c in range(3):
            forces[i, c] = -ell * nrm[i, c]
    _jacobian_push(F2, kp, forces, keep, jm_frame, jm_axis, jm_rev, jm_joint, jm_moves, out)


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


def pack_mlps(modules) -> tuple:
    """``nn.Sequential`` stacks of Linear, GroupNorm and LeakyReLU layers (what
    :func:`elmp.policy.pointnet2.mlp` builds) -> their weights as flat numba-ready arrays:
    ``(ranges (M,2): each stack's op range, kinds (n,): 0 linear / 1 group norm / 2 leaky ReLU,
    ip (n,3): out, in, has-bias or groups, fp (n,): eps or slope, w_oi / w_io: every linear
    weight flattened as (out, in) and as (in, out), woff (n,), vec: biases and norm affines,
    voff (n,))`` for :func:`_mlp`. Another layer raises TypeError (the caller keeps the tensors).
    A single row multiplies the (out, in) rows (BLAS gemv: 37 µs for the decoder's 1302 x 512
    layer against 78 µs the other way round), several rows the (in, out) matrix."""
    from torch import nn

    kinds, ip, fp, woff, voff, w_oi, vec, ranges = [], [], [], [], [], [], [], []
    nw = nv = 0

    def f32(t):
        return t.detach().cpu().float().numpy()

    for mod in modules:
        start = len(kinds)
        for m in mod.modules():
            if isinstance(m, nn.Sequential):
                continue
            woff.append(nw)
            voff.append(nv)
            if isinstance(m, nn.Linear):
                w = f32(m.weight)
                kinds.append(0), ip.append((w.shape[0], w.shape[1], int(m.bias is not None))), fp.append(0.0)
                w_oi.append(w.ravel())
                nw += w.size
                if m.bias is not None:
                    vec.append(f32(m.bias))
                    nv += w.shape[0]
            elif isinstance(m, nn.GroupNorm):
                if not m.affine:
                    raise TypeError("GroupNorm without affine weights")
                kinds.append(1), ip.append((m.num_groups, 0, 0)), fp.append(float(m.eps))
                vec += [f32(m.weight), f32(m.bias)]
                nv += 2 * m.num_channels
            elif isinstance(m, nn.LeakyReLU):
                kinds.append(2), ip.append((0, 0, 0)), fp.append(float(m.negative_slope))
            else:
                raise TypeError(f"no numpy form of {type(m).__name__}")
        ranges.append((start, len(kinds)))

    def cat(parts):
        return np.concatenate(parts).astype(np.float32) if parts else np.zeros(0, np.float32)

    kinds, ip, woff, w_oi = np.array(kinds, np.int64), np.array(ip, np.int64).reshape(-1, 3), \
        np.array(woff, np.int64), cat(w_oi)  # fmt: skip
    return (np.array(ranges, np.int64).reshape(-1, 2), kinds, ip, np.array(fp, np.float64), w_oi,
            io_from_oi(kinds, ip, woff, w_oi), woff, cat(vec), np.array(voff, np.int64))  # fmt: skip


def io_from_oi(kinds: np.ndarray, ip: np.ndarray, woff: np.ndarray, w_oi: np.ndarray) -> np.ndarray:
    """The (in, out) copy of every linear weight of :func:`pack_mlps` from the (out, in) one (a
    bundle stores only the latter; :func:`pack_mlps` makes it so too)."""
    w_io = np.empty_like(w_oi)
    for i in np.flatnonzero(kinds == 0):
        o, n, a = int(ip[i, 0]), int(ip[i, 1]), int(woff[i])
        w_io[a : a + o * n] = w_oi[a : a + o * n].reshape(o, n).T.ravel()
    return w_io


@_NJ
def _mlp(x, r0, r1, kinds, ip, fp, w_oi, w_io, woff, vec, voff):
    """The ops ``r0 .. r1`` of :func:`pack_mlps`'s arrays on x (N, C) float32 -> (N, C')."""
    for i in range(r0, r1):
        k = kinds[i]
        if k == 0:
            o, n = ip[i, 0], ip[i, 1]
            N = x.shape[0]
            if N == 1:
                y = np.empty((1, o), np.float32)
                y[0] = np.dot(w_oi[woff[i] : woff[i] + o * n].reshape((o, n)), np.ascontiguousarray(x[0]))
            else:
                y = np.dot(np.ascontiguousarray(x), w_io[woff[i] : woff[i] + o * n].reshape((n, o)))
            if ip[i, 2]:
                for a in range(N):
                    for c in range(o):
                        y[a, c] += vec[voff[i] + c]
            x = y
        elif k == 1:
            C = x.shape[1]
            x = _group_norm(x, ip[i, 0], fp[i], vec[voff[i] : voff[i] + C], vec[voff[i] + C : voff[i] + 2 * C])
        else:
            s = np.float32(fp[i])
            y = np.empty_like(x)
            for a in range(x.shape[0]):
                for c in range(x.shape[1]):
                    v = x[a, c]
                    y[a, c] = v if v > 0 else v * s
            x = y
    return x


@_NJ
def _step_row(F, q, kp_frame, kp_centres, kp_radius, tcp, tool_tcp, has_tool, txyz, tfeat, clear_w, xyz_w, kp_embed, k,
              lo, span, goal_norm, goal_q, pose, scene_feat, tool_feat, action_scale,
              ranges, kinds, ip, fp, w_oi, w_io, woff, vec, voff,
              jac, push_h, push_normal, push_scale, push_w, push_b, jm_frame, jm_axis, jm_rev, jm_joint, jm_moves,
              exact, exact_w, exact_b, scene, cells,
              look, look_target, look_n, look_i, look_embed, kin_origin, kin_parent, kin_jidx, kin_axis,
              kin_jtype):  # fmt: skip
    """:meth:`LocalPolicyNet.step` of one row in one compiled call: the keypoint block
    (:func:`_keypoint_features`), ``kp_out`` (stack 0 of the packed MLPs), the tool keypoints
    masked by ``has_tool``, the q encoding of ``[q, goal, goal − q]`` normalised (stack 1), the
    target pose and the TCP's error (stack 2), the decoder (stack 3), with ``jac`` the Jacobian
    head (:func:`_push_forces`, with ``push_h`` its MLP as stack 4; :func:`_jacobian_push`), with
    ``exact`` each keypoint's nearest scene point (:func:`_exact_clearance`, the row's ``scene`` cloud
    and its token ``cells``), with ``look`` the look-ahead at ``q + Δq``, ``look_n`` times (:func:`_look_push`, its MLP
    the stack ``look_i``, the FK from the ``kin_*`` arrays of :func:`elmp.robot.compiled.kin_arrays`)
    -> Δq (dof,)."""
    h, cmin, kp, rad, nbr = _keypoint_features(F, kp_frame, kp_centres, kp_radius, tcp, tool_tcp, txyz, tfeat,
                                               clear_w, xyz_w, kp_embed, k)  # fmt: skip
    if exact:
        ex, outward = _exact_clearance(kp, rad, nbr, scene, cells, exact_w, exact_b, h)
    else:
        ex, outward = np.zeros(h.shape[0], np.float32), np.zeros((h.shape[0], 3), np.float32)
    f = _mlp(h, ranges[0, 0], ranges[0, 1], kinds, ip, fp, w_oi, w_io, woff, vec, voff)  # (K, C)
    K, C = f.shape
    Ka = K - tool_tcp.shape[0]
    dof = q.shape[0]
    qn = np.empty((1, 3 * dof if goal_q else dof), np.float32)
    for j in range(dof):
        v = np.float32(2 * (q[j] - lo[j]) / span[j] - 1)
        qn[0, j] = v
        if goal_q:
            qn[0, dof + j] = goal_norm[j]
            qn[0, 2 * dof + j] = goal_norm[j] - v
    pe = np.empty((1, 24), np.float32)  # [target pose (12), its position − the TCP's, R_tcpᵀ R_target]
    for j in range(12):
        pe[0, j] = pose[j]
    for a in range(3):
        pe[0, 12 + a] = pose[a] - F[tcp, a, 3]
        for b in range(3):
            s = np.float32(0.0)
            for c in range(3):
                s += F[tcp, c, a] * pose[3 + c * 3 + b]
            pe[0, 15 + a * 3 + b] = s
    qe = _mlp(qn, ranges[1, 0], ranges[1, 1], kinds, ip, fp, w_oi, w_io, woff, vec, voff)
    pz = _mlp(pe, ranges[2, 0], ranges[2, 1], kinds, ip, fp, w_oi, w_io, woff, vec, voff)
    x = np.empty((1, K * C + K + scene_feat.shape[0] + tool_feat.shape[0] + qe.shape[1] + pz.shape[1]), np.float32)
    m = 0
    for i in range(K):
        keep = np.float32(1.0) if i < Ka else has_tool
        for c in range(C):
            x[0, m] = f[i, c] * keep
            m += 1
    for i in range(K):
        x[0, m] = cmin[i] * (np.float32(1.0) if i < Ka else has_tool)
        m += 1
    for part in (scene_feat, tool_feat, qe[0], pz[0]):
        for v in part:
            x[0, m] = v
            m += 1
    out = _mlp(x, ranges[3, 0], ranges[3, 1], kinds, ip, fp, w_oi, w_io, woff, vec, voff)[0] * action_scale
    if jac:
        keep = np.ones(K, np.float32)
        keep[Ka:] = has_tool
        r0, r1 = (ranges[4, 0], ranges[4, 1]) if push_h else (0, 0)
        forces = _push_forces(h, f, ex, outward, push_h, push_normal, push_scale, push_w, push_b, r0, r1, kinds, ip,
                              fp, w_oi, w_io, woff, vec, voff)  # fmt: skip
        _jacobian_push(F, kp, forces, keep, jm_frame, jm_axis, jm_rev, jm_joint, jm_moves, out)
        for _ in range(look_n if look else 0):  # (lookahead needs the head and exact clearance: LocalOptions)
            _look_push(q + out, kin_origin, kin_parent, kin_jidx, kin_axis, kin_jtype, kp_frame, kp_centres,
                       kp_radius, tcp, tool_tcp, keep, txyz, k, scene, cells, look_embed, look_target, pose,
                       push_scale, ranges[look_i, 0], ranges[look_i, 1], kinds, ip, fp, w_oi, w_io, woff, vec, voff,
                       jm_frame, jm_axis, jm_rev, jm_joint, jm_moves, out)  # fmt: skip
    return out


@numba.njit(parallel=True, cache=True, nogil=True)
def ball_query_kernel(c, x, r2, out):  # pragma: no cover - compiled
    """The ball query of :func:`elmp.policy.pointnet2.ball_query` on float32 arrays: centres c
    (B,S,3), points x (B,N,3), squared radius r2 -> out (B,S,k) int64: the first k points within
    the radius in index order, padded with the first; a centre with none takes its nearest."""
    B, S, _ = c.shape
    N = x.shape[1]
    K = out.shape[2]
    for job in numba.prange(B * S):
        b, s = job // S, job % S
        cx, cy, cz = c[b, s, 0], c[b, s, 1], c[b, s, 2]
        found = 0
        best, best_d = 0, np.inf
        for j in range(N):
            dx, dy, dz = x[b, j, 0] - cx, x[b, j, 1] - cy, x[b, j, 2] - cz
            d = dx * dx + dy * dy + dz * dz
            if d < r2:
                out[b, s, found] = j
                found += 1
                if found == K:
                    break
            elif found == 0 and d < best_d:
                best, best_d = j, d
        if found == 0:
            out[b, s, 0] = best
            found = 1
        for i in range(found, K):
            out[b, s, i] = out[b, s, 0]


def supports(net) -> bool:
    """Whether ``net`` (possibly wrapped in ``.module``) has a numpy step: the ``local`` kind,
    float32, on the CPU."""
    import torch

    from elmp.policy.local import LocalPolicyNet

    net = getattr(net, "module", net)
    return (
        isinstance(net, LocalPolicyNet) and net.kp_radius.device.type == "cpu" and net.kp_radius.dtype == torch.float32
    )


#: each network's packed weights (:func:`_weights`), with the parameter versions they were copied at
_PACKED: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def _f32(t) -> np.ndarray:
    """A float32 numpy copy of tensor ``t``."""
    return t.detach().cpu().float().numpy().copy()


#: the Jacobian head's arrays (:func:`jacobian_arrays`), as a bundle stores them
JACOBIAN_KEYS = ("push_w", "push_b", "jm_frame", "jm_axis", "jm_rev", "jm_joint", "jm_moves")


#: the Jacobian head's arrays of a network without it (never read: typed for the compiled step)
NO_JACOBIAN = {
    "push_h": False, "push_normal": False, "push_scale": np.float32(1.0),
    "push_w": np.zeros((0, 3), np.float32), "push_b": np.zeros(3, np.float32), "jm_frame": np.zeros(0, np.int64),
    "jm_axis": np.zeros((0, 3), np.float32), "jm_rev": np.zeros(0, np.float32), "jm_joint": np.zeros(0, np.int64),
    "jm_moves": np.zeros((0, 0), np.float32),
}  # fmt: skip


def token_cells_np(points: np.ndarray, n_tokens: int) -> np.ndarray:
    """:func:`elmp.policy.local.token_cells` in numpy: points (R,N,3) whose first ``n_tokens`` are
    the tokens -> (R,S,M) int64, each token's Voronoi cell (in point order), padded with the token."""
    R, N, _ = points.shape
    S = min(int(n_tokens), N)
    cells = []
    for r in range(R):
        p = points[r].astype(np.float32)
        owner = ((p[:, None, :] - p[None, :S, :]) ** 2).sum(-1).argmin(-1)  # (N,)
        owner[:S] = np.arange(S)  # (ties: a token owns itself)
        cells.append([np.flatnonzero(owner == t) for t in range(S)])
    M = max(len(c) for row in cells for c in row)
    out = np.repeat(np.arange(S, dtype=np.int64)[None, :, None], R, 0).repeat(M, 2)
    for r, row in enumerate(cells):
        for t, c in enumerate(row):
            out[r, t, : len(c)] = c
    return out


#: the look-ahead's arrays (:func:`look_arrays`) a bundle stores (the FK's come from the robot)
LOOK_KEYS = ("look_embed",)


def no_look() -> dict:
    """The look-ahead's arrays of a network without it (never read: typed for the compiled step)."""
    z = np.zeros
    return {"look": False, "look_target": False, "look_n": 0, "look_i": 0, "look_embed": z((0, 0), np.float32),
            "kin": (z((0, 4, 4)), z(0, np.int64), z(0, np.int64), z((0, 3)), z(0, np.int64))}  # fmt: skip


def look_arrays(net, robot) -> dict:
    """The look-ahead of ``net`` (``lookahead``): ``look_embed`` (K,8), ``look_target``, ``look_n``
    (``lookahead_steps``), the stack index ``look_i`` of its MLP in :func:`step_stacks` (the last),
    and ``kin`` the compiled FK's arrays of ``robot`` (:func:`elmp.robot.compiled.kin_arrays`);
    without it, :func:`no_look`."""
    if not net.opts.lookahead:
        return no_look()
    from elmp.robot.compiled import kin_arrays

    return {"look": True, "look_target": bool(net.opts.lookahead_target), "look_n": int(net.opts.lookahead_steps),
            "look_i": len(step_stacks(net)) - 1,
            "look_embed": _f32(net.look_embed), "kin": kin_arrays(robot)}  # fmt: skip


#: the exact-clearance arrays (:func:`exact_arrays`), as a bundle stores them
EXACT_KEYS = ("exact_w", "exact_b")

#: the exact-clearance arrays of a network without it (never read: typed for the compiled step)
NO_EXACT = {"exact": False, "exact_w": np.zeros((0, 4), np.float32), "exact_b": np.zeros(0, np.float32)}


def exact_arrays(net) -> dict:
    """``exact_clearance`` of ``net``: ``exact_w`` (H,4), ``exact_b`` (H,) of its linear map of
    ``[d − r, rel / d]``, and ``exact``; without it, ``exact`` False and empty arrays."""
    if not net.opts.exact_clearance:
        return dict(NO_EXACT)
    return {"exact": True, "exact_w": _f32(net.exact_proj.weight), "exact_b": _f32(net.exact_proj.bias)}


def jacobian_arrays(net) -> dict:
    """The Jacobian head of ``net`` as float32 / int64 arrays: ``push_w`` (C,3), ``push_b`` (3,) of a
    linear push (empty with an MLP push: ``push_h``, its stack packed as the step's fifth),
    ``push_scale``, the joint map of :func:`elmp.policy.local.joint_map` (``jm_joint`` the joint
    index of each actuated frame) and ``jac``; without the head, ``jac`` False and empty arrays."""
    if not net.opts.jacobian_head:
        return {"jac": False, **NO_JACOBIAN}
    a = _f32
    push_h = int(net.opts.push_hidden) > 0
    w, b = (np.zeros((0, 3), np.float32), np.zeros(3, np.float32)) if push_h else (a(net.push.weight).T.copy(),
                                                                                     a(net.push.bias))  # fmt: skip
    return {
        "jac": True, "push_h": push_h, "push_normal": bool(net.opts.push_normal),
        "push_scale": np.float32(net.opts.push_scale), "push_w": w, "push_b": b,
        "jm_frame": net.jm_frame.cpu().numpy().astype(np.int64), "jm_axis": a(net.jm_axis),
        "jm_rev": a(net.jm_revolute), "jm_joint": net.jm_joint.argmax(1).cpu().numpy().astype(np.int64),
        "jm_moves": a(net.jm_moves),
    }  # fmt: skip


def step_stacks(net) -> list:
    """The MLP stacks of ``net``'s step, in the order :func:`_step_row` reads them: ``kp_out``, the
    q and pose encoders, the decoder, the Jacobian head's MLP push where it has one, and the
    look-ahead's MLP where it has one."""
    extra = [net.push] if net.opts.jacobian_head and int(net.opts.push_hidden) > 0 else []
    look = [net.look] if net.opts.lookahead else []
    return [net.kp_out, net.q_encoder, net.pose_encoder, net.decoder, *extra, *look]


def _weights(net, builder) -> dict:
    """What :class:`NumpyStep` reads of ``net`` and its ``builder`` (float32 copies, the MLPs
    packed): copied once per network and kept while its parameters and buffers are unchanged (a
    rollout per planned problem would otherwise repack ~10 ms of weights; an optimizer step or
    ``load_state_dict`` bumps the tensors' versions and the copy is made again)."""
    tensors = [*net.parameters(), *net.buffers(), builder._lo, builder._span]
    version = tuple((id(t), t._version) for t in tensors)
    got = _PACKED.get(net)
    if got is not None and got[0] == version:
        return got[1]

    a = _f32
    w = {
        "kp_frame": net.kp_frame.cpu().numpy().astype(np.int64), "kp_centres": a(net.kp_centres),  # (Ka, 3)
        "kp_radius": a(net.kp_radius), "tcp": int(net.tcp_index), "n_tool": int(net.n_tool_kp),
        "k": int(net.opts.neighbours), "clear_w": a(net.clear_w),
        "xyz_w": a(net.xyz_proj.weight).T.copy(),  # (3, H), no bias
        "kp_embed": a(net.kp_embed), "mlps": pack_mlps(step_stacks(net)),
        "action_scale": a(net.action_scale), "goal_q": bool(net.cfg.goal_q),
        "lo": a(builder._lo), "span": a(builder._span),
    }  # fmt: skip
    w.update(jacobian_arrays(net))
    w.update(exact_arrays(net))
    w.update(look_arrays(net, builder.model.robot))
    _PACKED[net] = (version, w)
    return w


class NumpyStep:
    """:meth:`LocalPolicyNet.step` of ``policy`` (a :class:`~elmp.policy.networks.Policy` whose
    network :func:`supports`) on the context ``ctx`` of :meth:`Policy.context`, in numpy.

    ``step(q, frames)``: q (B, dof), frames (B, F, 4, 4) = FK(q), numpy or CPU tensors, one row
    per context row -> Δq (B, dof) float32 numpy."""

    def __init__(self, policy, ctx: dict):
        weights = getattr(policy, "weights", None)  # (a NumpyPolicy: its arrays and an array context)
        if weights is None:
            net = getattr(policy.net, "module", policy.net)
            if not supports(net):
                raise TypeError("NumpyStep needs a float32 local network on the CPU")
            weights = _weights(net, policy.builder)

        def a(t):
            return t.detach().cpu().float().numpy().copy() if hasattr(t, "detach") else np.array(t, np.float32)

        self.__dict__.update(weights)
        self.token_xyz = a(ctx["token_xyz"])  # (R, S, 3)
        self.token_feat = a(ctx["token_feat"])  # (R, S, H)
        self.scene_feat = a(ctx["scene_feat"])
        self.tool_feat = a(ctx["tool_feat"])
        self.tool_tcp = np.ascontiguousarray(a(ctx["tool_tcp"])[:, : self.n_tool])
        self.has_tool = a(ctx["has_tool"])
        self.pose = a(ctx["pose"])
        self.goal_norm = a(ctx["goal_norm"]) if self.goal_q else None
        R = self.token_xyz.shape[0]
        if self.exact:  # each row's scene cloud and its tokens' cells (Policy.context / NumpyPolicy.context)
            self.scene = a(ctx["scene"])
            c = ctx["cells"]
            self.cells = np.ascontiguousarray(c.cpu().numpy() if hasattr(c, "cpu") else c, dtype=np.int64)
        else:
            self.scene, self.cells = np.zeros((R, 0, 3), np.float32), np.zeros((R, 0, 0), np.int64)

    def __call__(self, q, frames) -> np.ndarray:
        q = np.ascontiguousarray(q, dtype=np.float32)
        F = np.ascontiguousarray(frames, dtype=np.float32)
        out = np.empty(q.shape, np.float32)
        goal = self.goal_norm if self.goal_q else np.zeros_like(q)
        for b in range(q.shape[0]):
            out[b] = _step_row(
                F[b], q[b], self.kp_frame, self.kp_centres, self.kp_radius, self.tcp, self.tool_tcp[b],
                np.float32(self.has_tool[b]), self.token_xyz[b], self.token_feat[b], self.clear_w, self.xyz_w,
                self.kp_embed, self.k, self.lo, self.span, goal[b], self.goal_q, self.pose[b], self.scene_feat[b],
                self.tool_feat[b], self.action_scale, *self.mlps, self.jac, self.push_h, self.push_normal,
                self.push_scale, self.push_w, self.push_b, self.jm_frame, self.jm_axis, self.jm_rev, self.jm_joint,
                self.jm_moves, self.exact, self.exact_w, self.exact_b, self.scene[b], self.cells[b], self.look,
                self.look_target, self.look_n, self.look_i, self.look_embed, *self.kin)  # fmt: skip
        return out


__all__ = ["NumpyStep", "pack_mlps", "supports"]
