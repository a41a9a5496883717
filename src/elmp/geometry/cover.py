"""Balls that contain a convex polytope exactly: a tighter bound for continuous checks.

A link's single bounding ball says little about how near two elongated links are. Cut the
convex hull into ``k`` slabs across its longest principal axis; each slab of a convex polytope is
itself convex, and its vertices are the hull's vertices inside the slab and the points where the
hull's edges cross the slab's two planes. A ball that contains those points contains their convex
hull — the whole slab — so the ``k`` balls together contain the polytope, and

    dist(P, X) >= min_i (dist(c_i, X) − r_i)

holds for any set X (a signed distance at ``c_i`` bounds the distance from the ball), with no
sampling anywhere.
"""

from __future__ import annotations

import numpy as np


def ball_of(points: np.ndarray) -> tuple[np.ndarray, float]:
    """A ball that contains ``points`` (n, 3), n >= 1 -> (centre (3,), radius): Ritter's
    bounding sphere (two passes), grown to the farthest point, so that every point is inside."""
    p = np.asarray(points, dtype=np.float64)
    a = p[np.argmax(np.linalg.norm(p - p[0], axis=1))]
    b = p[np.argmax(np.linalg.norm(p - a, axis=1))]
    c, r = 0.5 * (a + b), 0.5 * float(np.linalg.norm(b - a))
    for x in p:  # Ritter's growth step, then the exact farthest distance as the radius
        d = float(np.linalg.norm(x - c))
        if d > r:
            r_new = 0.5 * (r + d)
            c = c + (d - r_new) / d * (x - c)
            r = r_new
    box_c = 0.5 * (p.min(axis=0) + p.max(axis=0))
    r_c = float(np.linalg.norm(p - c, axis=1).max())
    r_b = float(np.linalg.norm(p - box_c, axis=1).max())
    return (c, r_c) if r_c <= r_b else (box_c, r_b)


def convex_cover(vertices: np.ndarray, faces: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
    """``k`` balls whose union contains the convex polytope with ``vertices`` (V, 3) and
    triangular ``faces`` (F, 3) (its hull triangulation) -> centres (k, 3), radii (k,); see the
    module docstring. ``k = 1`` is one ball around all vertices."""
    V = np.asarray(vertices, dtype=np.float64)
    F = np.asarray(faces, dtype=np.int64)
    k = max(1, int(k))
    mean = V.mean(axis=0)
    axis = np.linalg.svd(V - mean, full_matrices=False)[2][0]
    t = (V - mean) @ axis
    cuts = np.linspace(t.min(), t.max(), k + 1)
    pairs = np.sort(np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]]), axis=1)
    key = np.unique(pairs[:, 0] * len(V) + pairs[:, 1])  # each edge once (as one integer per edge)
    edges = np.stack([key // len(V), key % len(V)], axis=1)
    ta, tb = t[edges[:, 0]], t[edges[:, 1]]
    centres, radii = [], []
    for i in range(k):
        lo, hi = cuts[i], cuts[i + 1]
        pts = [V[(t >= lo) & (t <= hi)]]
        for plane in (lo, hi):  # the hull's edges that cross this plane, at the crossing
            cross = (np.minimum(ta, tb) < plane) & (np.maximum(ta, tb) > plane)
            if cross.any():
                e = edges[cross]
                f = ((plane - ta[cross]) / (tb[cross] - ta[cross]))[:, None]
                pts.append(V[e[:, 0]] + f * (V[e[:, 1]] - V[e[:, 0]]))
        c, r = ball_of(np.concatenate(pts))
        centres.append(c)
        radii.append(r * (1.0 + 1e-9) + 1e-12)  # rounding
    return np.array(centres), np.array(radii)
