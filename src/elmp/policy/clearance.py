"""Clearance projection: after each policy step, push the collision spheres out of the observed cloud.

The network proposes ``q' = q + Δq``. Its failures are mostly contacts, nearly all of the tool,
and shallow (median depth ~2 cm): the policy grazes the obstacle it moves past. The projection
moves ``q'`` by a few gradient steps on

    E(q) = Σ_i relu(margin − d_i(q))²,   d_i(q) = ‖c_i(q) − p_i‖ − r_i,

where ``c_i(q)`` are the robot's and the tool's collision-sphere centres (FK), ``r_i`` their radii
and ``p_i`` each centre's nearest point of a **scene cloud** (found without gradient; the
gradient of ``d_i`` is the sphere's outward normal pulled back through the kinematic Jacobian):
points only, as the policy sees the scene — a denser sample of the same surfaces than the
network's observation (:func:`clearance_clouds`), a point-cloud scene's own points, or in
``deploy`` the camera's whole cloud — so it runs wherever the network runs, and it is
deterministic.

It is a reactive correction, not a planner: it never looks ahead, cannot get the arm out of a
dead end, and a sphere between two cloud points farther apart than its margin allows is not
seen. What it guarantees is only what is computed: a configuration it returns has moved downhill
on ``E`` (or is unchanged when every sphere already clears the cloud by ``margin``). Every result
is still verified by the mesh checker downstream.

The fixed base's spheres are left out (:meth:`RobotModel.env_radii`), as are the tool's padding
spheres (radius ``−FAR``) and rows whose scene is empty (``has_scene`` false).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from elmp.errors import InputError
from elmp.geometry.compiled import _NJ, grid_nearest
from elmp.policy.config import ClearanceConfig
from elmp.robot.compiled import _centres, _fk

if TYPE_CHECKING:  # (annotations only: the numpy path runs without torch)
    import torch

#: m: how much farther than the margin needs the numpy projection looks up a sphere's nearest point
#: (:meth:`CloudClearance._project_numpy`), so that a sphere found clear is skipped for a while
SKIP_REACH = 0.2
#: the rows' clouds lie this many times their largest coordinate (+ ROW_GAP m) apart in the shared KD-tree
ROW_SPREAD, ROW_GAP = 4.0, 10.0


class CloudClearance:
    """The clearance of a batch of problems' spheres to their scene clouds, and the projection.

    Parameters
    ----------
    model : RobotModel
    scene : (B, N, 3) tensor — each problem's scene cloud (world frame).
    tool_spheres : (B, Mt, 4) tensor or None — tool spheres in the TCP frame (padding radius −FAR).
    has_scene : (B,) bool tensor or None — rows whose cloud is real (default: all); a row without
        a scene is never moved.
    config : ClearanceConfig
    target : (B, 3) tensor or None — target TCP positions (for ``config.taper``; needed when it is > 0).
    point_radius : (B,) tensor or None — the radius of each row's cloud points (a point-cloud
        scene's ``point_radius``; default 0).
    """

    def __init__(self, model, scene: torch.Tensor, tool_spheres: torch.Tensor | None = None,
                 has_scene: torch.Tensor | None = None, config: ClearanceConfig | None = None,
                 target: torch.Tensor | None = None, point_radius: torch.Tensor | None = None):  # fmt: skip
        import torch

        self.model = model
        self.config = config or ClearanceConfig()
        dt, dev = model.dtype, model.device
        # an expanded batch (stride 0: the hybrid's K rollouts of one problem) shares one cloud: one
        # tree over it, not over K copies
        self._shared = scene.dim() == 3 and scene.shape[0] > 1 and scene.stride(0) == 0
        self.scene = scene.to(dtype=dt, device=dev)
        self._points = (self.scene[0] if self._shared else self.scene).reshape(-1, 3)  # what the tree's indices index
        if self.scene.dim() != 3 or self.scene.shape[-1] != 3:
            raise InputError(f"expected a (B, N, 3) cloud, got shape {tuple(self.scene.shape)}", "scene")
        B = self.scene.shape[0]
        self.tool_spheres = None if tool_spheres is None else tool_spheres.to(dtype=dt, device=dev)
        hs = torch.ones(B, dtype=torch.bool, device=dev) if has_scene is None else has_scene.to(dev).bool()
        self.has_scene = hs & (self.scene.shape[1] > 0)
        raw = self.scene[:1] if self._shared else self.scene
        self._set_cloud(raw.detach().cpu().double().numpy())
        if self.config.taper > 0 and target is None:
            raise InputError("a tapered margin needs the target positions", "target")
        self.target = None if target is None else target.to(dtype=dt, device=dev).reshape(B, 3)
        radii = [float(model.sphere_radii.max())]
        if self.tool_spheres is not None and self.tool_spheres.numel():
            radii.append(float(self.tool_spheres[..., 3].max()))
        self._max_radius = max(radii)
        self.point_radius = torch.zeros(B, dtype=dt, device=dev) if point_radius is None else \
            torch.as_tensor(point_radius, dtype=dt, device=dev).reshape(B)  # fmt: skip
        self._max_point_radius = float(self.point_radius.max())
        self._np = None  # the arrays of the numpy projection (:meth:`_arrays`), built on first use
        # per row, the sphere centres of the last numpy check and a lower bound of their clearance
        # there (:meth:`_project_numpy` skips the spheres that cannot have come within the margin)
        self._seen: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None

    @classmethod
    def from_arrays(cls, tables, scene: np.ndarray, tool_spheres: np.ndarray | None = None,
                    has_scene: np.ndarray | None = None, config: ClearanceConfig | None = None,
                    target: np.ndarray | None = None,
                    point_radius: np.ndarray | None = None) -> CloudClearance:  # fmt: skip
        """The projection of numpy arrays (the parameters of the class, as arrays), without torch:
        ``tables`` holds the robot's ``robot``, ``spheres``, ``static_mask`` and ``tcp_index``
        (:class:`~elmp.robot.tables.RobotTables`). It has :meth:`project_array` only (the numpy
        planning path); a broadcast batch (stride 0) shares one tree, as an expanded tensor does."""
        self = cls.__new__(cls)
        self.model, self.config = tables, config or ClearanceConfig()
        scene = np.asarray(scene, dtype=np.float64)
        if scene.ndim != 3 or scene.shape[-1] != 3:
            raise InputError(f"expected a (B, N, 3) cloud, got shape {tuple(scene.shape)}", "scene")
        B, N = scene.shape[:2]
        self._shared = B > 1 and scene.strides[0] == 0
        self._set_cloud(scene[:1] if self._shared else scene)
        if self.config.taper > 0 and target is None:
            raise InputError("a tapered margin needs the target positions", "target")
        ts = None if tool_spheres is None else np.asarray(tool_spheres, dtype=np.float64)
        # (in float32, as the tensor projection of a float32 model takes it)
        self._max_radius = max([float(np.float32(tables.spheres.radii.max()))] + (
            [float(np.float32(ts[..., 3].max()))] if ts is not None and ts.size else []))  # fmt: skip
        pr = np.zeros(B) if point_radius is None else np.asarray(point_radius, dtype=np.float64).reshape(B)
        self._max_point_radius = float(pr.max()) if B else 0.0
        hs = np.ones(B, bool) if has_scene is None else np.asarray(has_scene, dtype=bool).reshape(B)
        tgt = None if target is None else np.asarray(target, np.float64).reshape(B, 3)
        robot = tables.robot
        self._np = self._layout(tables.spheres, tables.static_mask, tables.tcp_index, ts, pr, hs & (N > 0), tgt,
                                np.asarray(robot.lower, np.float64), np.asarray(robot.upper, np.float64))  # fmt: skip
        self._seen = None
        return self

    def _set_cloud(self, raw: np.ndarray) -> None:
        """The clouds ``raw`` (R, N, 3) float64, one row per problem (one for a shared batch); their
        look-up structures are built on first use: the KD-tree for the tensor path
        (:meth:`_kdtree`), the cell grids for the numpy one (:meth:`_grids`)."""
        self._raw = np.ascontiguousarray(raw, dtype=np.float64)
        self._has_cloud = raw.shape[1] > 0
        self._tree, self._grid = None, None
        # farther apart than any cloud point and any sphere centre (within the arm's reach) are from the origin
        self._row_offset = ROW_SPREAD * max(float(np.abs(raw).max()), 2.0) + ROW_GAP if self._has_cloud else 0.0

    def _kdtree(self):
        """The KD-tree over every row's cloud, row b shifted by b * offset along x: a query
        shifted the same way finds its nearest point in its own row (the rows lie farther apart
        than any scene is wide): a query costs O(log N) per sphere where a dense cdist costs O(N)."""
        if self._tree is None:
            from scipy.spatial import cKDTree

            pts = self._raw + self._offsets(len(self._raw))[:, None]
            # (a sliding-midpoint tree without compaction: cheaper to build, queries as fast)
            self._tree = cKDTree(pts.reshape(-1, 3), balanced_tree=False, compact_nodes=False)
        return self._tree

    def _grids(self) -> tuple:
        """Each row's cloud binned into cubic cells (:func:`elmp.geometry.compiled.cell_sort`) of
        half the numpy projection's look-up reach: (lo (R, 3), h, dims (R, 3), base (R,) — the
        row's first cell in ``start`` —, start, the cell-sorted points (R·N, 3))."""
        if self._grid is None:
            from elmp.geometry.compiled import cell_sort

            R, N, _ = self._raw.shape
            h = 0.5 * (self._bound() + SKIP_REACH)
            lo, dims, base, starts, pts = np.zeros((R, 3)), np.zeros((R, 3), np.int64), np.zeros(R, np.int64), [], []
            n_cells = 0
            for r in range(R):
                lo[r], dims[r], start, order = cell_sort(self._raw[r], h)
                base[r] = n_cells + r  # (each row's start array has one entry more than its cells)
                n_cells += int(np.prod(dims[r]))
                starts.append(start + r * N)
                pts.append(self._raw[r][order])
            self._grid = (lo, float(h), dims, base, np.concatenate(starts), np.concatenate(pts))
        return self._grid

    def _offsets(self, rows) -> np.ndarray:
        """(len(rows), 3) the shift of each row's cloud in the shared KD-tree."""
        rows = np.arange(rows) if np.isscalar(rows) else np.asarray(rows)
        out = np.zeros((len(rows), 3))
        if not self._shared:  # (a shared cloud is row 0's for every row)
            out[:, 0] = rows * self._row_offset
        return out

    def nearest(self, centres: torch.Tensor, rows: torch.Tensor | None = None, bound: float = np.inf) -> torch.Tensor:
        """centres (B, M, 3) -> (B, M) long: each centre's nearest point of its row's cloud, as an
        index into the flattened clouds, or -1 where none lies within ``bound`` (m) (no grad; a
        bound lets the KD-tree give up early on the many spheres far from everything)."""
        import torch

        B, M, _ = centres.shape
        row = np.arange(B) if rows is None else rows.cpu().numpy()
        keys = (centres.detach().cpu().double().numpy() + self._offsets(row)[:, None]).reshape(-1, 3)
        finite = np.isfinite(keys).all(-1)  # a non-finite configuration (a bad network output) has no nearest point
        keys[~finite] = 0.0
        tree = self._kdtree()
        _, flat = tree.query(keys, k=1, distance_upper_bound=bound)
        flat = np.where((flat >= tree.n) | ~finite, -1, flat)  # beyond the bound: no point
        return torch.as_tensor(flat, dtype=torch.long, device=centres.device).reshape(B, M)

    def distances(self, frames: torch.Tensor, rows: torch.Tensor | None = None, bound: float = np.inf,
                  nearest: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:  # fmt: skip
        """frames (B,F,4,4) = FK(q) -> (B, M[+Mt]) ``‖c − p‖ − r`` per sphere (differentiable in
        the frames; ``FAR`` for left-out spheres, rows without a scene and centres with no cloud
        point within ``bound``), and the nearest-point indices used (:meth:`nearest`; pass them
        back as ``nearest`` to reuse them at the same frames)."""
        import torch

        from elmp.geometry.primitives import FAR

        pick = (lambda v: v) if rows is None else (lambda v: v.index_select(0, rows))
        ts = None if self.tool_spheres is None else pick(self.tool_spheres)
        c, r = self.model.all_spheres(frames, ts)
        r = self.model.env_radii(r)
        if not self._has_cloud:
            return torch.full_like(r, FAR), torch.full(r.shape, -1, dtype=torch.long, device=r.device)
        idx = self.nearest(c, rows, bound) if nearest is None else nearest
        p = self._points.index_select(0, idx.clamp_min(0).reshape(-1)).reshape(c.shape)
        d = (c - p).square().sum(-1).clamp_min(1e-18).sqrt() - r - pick(self.point_radius)[:, None]
        keep = pick(self.has_scene)[:, None] & (idx >= 0) & (r > -FAR / 2)
        return torch.where(keep, d, torch.full_like(d, FAR)), idx

    def margins(self, frames: torch.Tensor, rows: torch.Tensor | None = None) -> torch.Tensor:
        """(B, 1) the margin of each row at these frames: ``margin``, tapered near the target."""
        import torch

        m = torch.full((frames.shape[0], 1), self.config.margin, dtype=frames.dtype, device=frames.device)
        if self.config.taper > 0:
            tgt = self.target if rows is None else self.target.index_select(0, rows)
            dist = (self.model.tcp(frames)[:, :3, 3].detach() - tgt).norm(dim=-1, keepdim=True)
            m = m * (dist / self.config.taper).clamp(0, 1)
        return m

    def _arrays(self) -> dict:
        """float64 numpy copies of what the numpy projection reads, per row (once per projection):
        see :func:`_layout`."""
        if self._np is None:
            m = self.model

            def f64(t):
                return None if t is None else t.detach().cpu().double().numpy()

            self._np = self._layout(m.spheres, m.static_spheres.cpu().numpy(), m.tcp_index, f64(self.tool_spheres),
                                    f64(self.point_radius), self.has_scene.cpu().numpy(), f64(self.target),
                                    f64(m.lower), f64(m.upper))  # fmt: skip
        return self._np

    def _layout(self, spheres, static_mask, tcp_index: int, tool_spheres, point_radius, has_scene, target, lower,
                upper) -> dict:  # fmt: skip
        """The numpy projection's arrays, from numpy inputs (B rows): every sphere's centre in its
        frame (robot, then tool: (B, M+Mt, 3)), frame, effective radius (radius + the cloud's point
        radius; ``-FAR`` where left out: the fixed base ``static_mask``, the tool's padding, a row
        without a scene), the targets and the joint limits (the cloud is looked up in
        :meth:`_grids`)."""
        from elmp.geometry.primitives import FAR
        from elmp.robot.compiled import sphere_layout

        B = len(has_scene)
        radii = spheres.radii.astype(np.float64).copy()
        radii[np.asarray(static_mask, dtype=bool)] = -FAR  # the fixed base: left out, as env_radii does
        frame, local = sphere_layout(spheres.frame, spheres.centres, tcp_index, tool_spheres, B)
        r = np.broadcast_to(radii, (B, len(radii)))
        if tool_spheres is not None:
            r = np.concatenate([r, tool_spheres[..., 3]], 1)
        left_out = (r <= -FAR / 2) | ~np.asarray(has_scene, dtype=bool)[:, None]
        return {
            "local": local, "frame": frame, "radius": np.where(left_out, -FAR, r + point_radius[:, None]),
            "target": target, "lower": lower, "upper": upper,
        }  # fmt: skip

    def project_array(self, q: np.ndarray, rows: np.ndarray | None = None) -> np.ndarray:
        """:meth:`project` of an array (B, dof) of the rows ``rows`` (all: None) -> an array of q's
        dtype (q itself where nothing moved): the rollout's, on the CPU without tensors."""
        if not self.config.active or not self._has_cloud:
            return q
        return self._project_numpy(q, rows, self._bound())

    def _bound(self) -> float:
        """The KD-tree bound: only points within the margin of a sphere's surface matter."""
        return self.config.margin + self._max_radius + self._max_point_radius + 1e-6

    def _project_numpy(self, q, rows, bound: float):
        """:meth:`project` on the CPU: float64 numpy with the compiled FK and sphere centres, and
        the gradient of ``E`` through the compiled Jacobian (:func:`~elmp.robot.compiled.points_jacobian_t`)
        instead of autograd — the same iterations, nearest points, bound and steps as the tensor
        path (tested to agree to float rounding); most policy steps end at the first check. Rows
        whose configuration is not finite are left as they are.

        Only the spheres that may be within the margin are looked up: a sphere's clearance is
        1-Lipschitz in its centre, so one whose clearance at the last check (or a lower bound of
        it: ``bound − r`` where the tree found no point within ``bound``) less how far its centre
        has moved since is at least the margin has no penetration, and adds nothing to ``E`` or its
        gradient — the result is the same as querying every sphere (tested)."""
        from elmp.geometry.primitives import FAR
        from elmp.robot.compiled import kin_arrays, points_jacobian_t

        cfg = self.config
        a = self._arrays()
        row = slice(None) if rows is None else np.asarray(rows.cpu() if hasattr(rows, "cpu") else rows)
        tensor = hasattr(q, "detach")  # (a tensor: torch is imported, and the result is one too)
        x = (q.cpu().numpy() if tensor else q).astype(np.float64)
        local, radius = a["local"][row], a["radius"][row]
        finite = np.isfinite(x).all(-1)
        lo, hi = a["lower"], a["upper"]
        grid = self._grids()
        moved = False
        rix = np.arange(len(radius)) if rows is None else np.asarray(row, dtype=np.int64)
        grid_row = np.zeros(len(rix), np.int64) if self._shared else rix
        if self._seen is None:
            n_rows, n_sph = a["radius"].shape
            self._seen = (np.zeros((n_rows, n_sph, 3)), np.full((n_rows, n_sph), -np.inf), np.zeros(n_rows, bool))
        seen_c, seen_d, seen = self._seen
        kin = kin_arrays(self.model.robot)
        target = a["target"][row] if cfg.taper > 0 else np.zeros((len(x), 3))
        for _ in range(cfg.iterations):
            # FK, sphere centres, margins and the spheres to look up, in one compiled call (most
            # policy steps end here: no sphere can be within its margin)
            F, c, d, ask, m = _check_rows(x, finite, *kin, a["frame"], local, radius, seen_c, seen_d, seen, rix,
                                          float(cfg.margin), float(cfg.taper), target, int(self.model.tcp_index),
                                          -FAR / 2)  # fmt: skip
            if not ask.any():
                break
            # the nearest cloud point of each sphere asked, its clearance and penetration, in one
            # compiled call (looked up farther than the margin needs: a sphere found far clear is
            # not asked again for as long as its motion stays within its clearance)
            diff, norm, pen, hit = _look_up(c, ask, d, m, radius, finite, rix, grid_row, seen_d, bound + SKIP_REACH,
                                            *grid)  # fmt: skip
            if not hit:
                break
            # dE/dc_i = -2 pen_i n_i (n_i the outward normal), pulled back through each sphere's Jacobian
            g = points_jacobian_t(self.model.robot, F, a["frame"], c, (-2.0 * pen / norm)[..., None] * diff)
            corr = np.nan_to_num(cfg.step * g, nan=0.0, posinf=0.0, neginf=0.0)
            if cfg.max_correction > 0:
                corr = np.clip(corr, -cfg.max_correction, cfg.max_correction)
            x = np.where(finite[:, None], np.clip(x - corr, lo, hi), x)
            moved = True
        if not moved:
            return q
        if tensor:
            import torch

            return torch.from_numpy(x).to(q.dtype)
        return x.astype(q.dtype)

    def project(self, q: torch.Tensor, rows: torch.Tensor | None = None, tensors: bool = False) -> torch.Tensor:
        """q (B, dof) -> the projected configurations (B, dof), clamped to the joint limits (no
        gradient). Stops early once no sphere of the batch is within its margin. On the CPU in
        numpy (:meth:`_project_numpy`) unless ``tensors``; on other devices with tensors."""
        import torch

        cfg = self.config
        q = q.detach()
        if not cfg.active:
            return q
        bound = self._bound()
        if not self._has_cloud:
            return q  # no cloud: nothing to keep clear of
        if q.device.type == "cpu" and not tensors:
            return self._project_numpy(q, rows, bound)
        lo, hi = self.model.lower.to(q.dtype), self.model.upper.to(q.dtype)
        cap = cfg.max_correction
        for _ in range(cfg.iterations):
            with torch.no_grad():  # the check alone (most steps stop here) builds no graph
                frames = self.model.frames(q)
                d, idx = self.distances(frames, rows, bound)
                if not bool((d < self.margins(frames, rows)).any()):
                    break
            with torch.enable_grad():
                qq = q.clone().requires_grad_(True)
                frames = self.model.frames(qq)
                d, _ = self.distances(frames, rows, nearest=idx)  # the same q: the same nearest points
                pen = torch.relu(self.margins(frames, rows) - d)
                (g,) = torch.autograd.grad(pen.square().sum(), qq)
            # bounded per joint and iteration (a deep penetration must not fling the arm), rows with a
            # non-finite gradient (a non-finite q) left as they are
            corr = torch.nan_to_num(cfg.step * g, nan=0.0, posinf=0.0, neginf=0.0)
            if cap > 0:
                corr = corr.clamp(-cap, cap)
            q = torch.clamp(q - corr, lo, hi)
        return q


@_NJ
def _look_up(c, ask, d, m, radius, finite, rix, grid_row, seen_d, ub, lo, h, dims, base, start, pts):
    """The look-ups of :meth:`CloudClearance._project_numpy` after its check: for each sphere
    asked (``ask`` (B, M)), its nearest point of its row's cloud closer than ``ub``
    (:func:`~elmp.geometry.compiled.grid_nearest`, exact), the offset from it (``diff``), its
    distance (``norm``, 1 where none) and the clearance ``d`` (distance − radius; ``ub`` − radius
    where no point is that close: a lower bound), written into ``d``; the penetrations
    ``max(m_b − d, 0)`` of the spheres asked; the rows' clearances recorded in ``seen_d`` (−inf for
    a non-finite row). -> diff (B, M, 3), norm (B, M), pen (B, M), whether any penetrates."""
    B, M = ask.shape
    diff = np.zeros((B, M, 3))
    norm = np.ones((B, M))
    pen = np.zeros((B, M))
    hit = False
    for b in range(B):
        g = grid_row[b]
        for i in range(M):
            if ask[b, i]:
                j, _ = grid_nearest(c[b, i, 0], c[b, i, 1], c[b, i, 2], ub, lo[g], h, dims[g], base[g], start, pts)
                if j >= 0:
                    dx, dy, dz = c[b, i, 0] - pts[j, 0], c[b, i, 1] - pts[j, 1], c[b, i, 2] - pts[j, 2]
                    nq = math.sqrt(max(dx * dx + dy * dy + dz * dz, 1e-18))
                    diff[b, i, 0], diff[b, i, 1], diff[b, i, 2] = dx, dy, dz
                    norm[b, i] = nq
                    d[b, i] = nq - radius[b, i]
                else:
                    d[b, i] = ub - radius[b, i]
                pen[b, i] = max(m[b] - d[b, i], 0.0)
                hit = hit or pen[b, i] > 0.0
            seen_d[rix[b], i] = d[b, i] if finite[b] else -np.inf
    return diff, norm, pen, hit


@_NJ
def _check_rows(
    x,
    finite,
    origin,
    parent,
    jidx,
    axis,
    jtype,
    frame,
    local,
    radius,
    seen_c,
    seen_d,
    seen,
    rix,
    margin,
    taper,
    target,
    tcp,
    left_out,
):  # pragma: no cover - compiled
    """The check of :meth:`CloudClearance._project_numpy` before its look-ups, rows x (B, dof):
    frames (B,F,4,4), sphere centres (B,M,3), each sphere's clearance lower bound from the
    last check (its clearance there less how far its centre moved; -inf: never checked; inf
    for a non-finite row), which spheres to look up (the bound under the row's margin, a
    finite row, a sphere not left out) and each row's margin (tapered near ``target``). The
    last check's centres and bounds of the rows ``rix`` become these."""
    B, M = x.shape[0], local.shape[1]
    nF = origin.shape[0]
    F = np.empty((B, nF, 4, 4))
    c = np.empty((B, M, 3))
    lower = np.empty((B, M))
    ask = np.zeros((B, M), np.bool_)
    m = np.full(B, margin)
    zero = np.zeros(x.shape[1])
    for b in range(B):
        r = rix[b]
        F[b] = _fk(x[b] if finite[b] else zero, origin, parent, jidx, axis, jtype)
        if taper > 0:
            e0 = F[b, tcp, 0, 3] - target[b, 0]
            e1 = F[b, tcp, 1, 3] - target[b, 1]
            e2 = F[b, tcp, 2, 3] - target[b, 2]
            m[b] = margin * min(np.sqrt(e0 * e0 + e1 * e1 + e2 * e2) / taper, 1.0)
        c[b] = _centres(F[b], frame, local[b])
        for i in range(M):
            if not finite[b]:
                lower[b, i] = np.inf
            elif seen[r]:
                mv = 0.0
                for k in range(3):
                    mv += (c[b, i, k] - seen_c[r, i, k]) ** 2
                lower[b, i] = seen_d[r, i] - np.sqrt(mv)
            else:
                lower[b, i] = -np.inf
            ask[b, i] = finite[b] and radius[b, i] > left_out and lower[b, i] < m[b]
            for k in range(3):
                seen_c[r, i, k] = c[b, i, k]
            seen_d[r, i] = lower[b, i] if finite[b] else -np.inf
        seen[r] = finite[b]
    return F, c, lower, ask, m


def clearance_clouds_np(problems, n: int, seeds) -> dict[str, np.ndarray]:
    """The clouds the projection keeps clear of, one per problem: ``n`` points sampled from its
    scene (``Scene.sample_surface``: by area on primitives, a cloud's own points) with the generator
    ``default_rng([seed, CLOUD_STREAM])`` of its own seed (so batching does not change them) ->
    ``scene`` (B, n, 3) float64, ``has_scene`` (B,) bool, ``point_radius`` (B,) float64."""
    pts = np.zeros((len(problems), n, 3))
    has = np.zeros(len(problems), dtype=bool)
    rad = np.zeros(len(problems))
    for b, (p, seed) in enumerate(zip(problems, seeds)):
        scene = p.scene
        if not (scene.has_primitives or scene.cloud is not None) or n == 0:
            continue
        pts[b] = scene.sample_surface(n, np.random.default_rng([int(seed), CLOUD_STREAM]))
        has[b] = True
        rad[b] = cloud_radii([p])[0]
    return {"scene": pts, "has_scene": has, "point_radius": rad}


def clearance_clouds(problems, n: int, seeds) -> dict[str, torch.Tensor]:
    """:func:`clearance_clouds_np` as tensors."""
    import torch

    return {k: torch.as_tensor(v) for k, v in clearance_clouds_np(problems, n, seeds).items()}


#: the random stream of :func:`clearance_clouds` beside a problem's observation stream
CLOUD_STREAM = 7


def clearance_for(model, config: ClearanceConfig, statics: dict, target: torch.Tensor, clouds: dict | None = None,
                  point_radius=None):  # fmt: skip
    """The :class:`CloudClearance` of a batch: on ``clouds`` (from :func:`clearance_clouds`) when
    ``config.cloud_points`` > 0, else on the observation cloud of ``statics`` (``point_radius``
    (B,): the radius of its points, a point-cloud scene's); None when the projection is off."""
    if config is None or not config.active:
        return None
    tool = statics["tool_spheres"]
    if config.cloud_points > 0:
        if clouds is None:
            raise InputError("the projection's clouds (clearance_clouds) are needed when cloud_points > 0",
                             "clearance_clouds")  # fmt: skip
        return CloudClearance(model, clouds["scene"], tool, clouds["has_scene"], config, target,
                              clouds["point_radius"])  # fmt: skip
    return CloudClearance(model, statics["scene"], tool, statics.get("has_scene"), config, target, point_radius)


def cloud_radii(problems) -> list[float]:
    """Each problem's scene-cloud point radius (0 for primitives only)."""
    return [p.scene.cloud.radius if p.scene.cloud is not None else 0.0 for p in problems]


__all__ = [
    "ClearanceConfig",
    "CloudClearance",
    "clearance_clouds",
    "clearance_clouds_np",
    "clearance_for",
    "cloud_radii",
    "CLOUD_STREAM",
]
