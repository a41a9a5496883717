"""The policy's observation, built the same way for BC, APG, evaluation and deployment.

An observation of one problem at configuration q is

- ``points (N, 4)``: xyz + class — 0 robot+tool at q (from FK, never from a camera), 1 scene,
  2 gripper+tool at the target; N = n_robot + n_scene + n_target of the preset;
- ``q_norm (7,)``: q mapped to [−1, 1] by the joint limits;
- ``pose (12,)``: target TCP position + row-major rotation;
- ``tool_box (7,)``: [has tool, AABB centre (3), half extents (3)] in the TCP frame (the input of
  the bounding-box-tool network; zeros for the bare gripper).

What never changes during a rollout is computed once per problem (:func:`problem_statics`):
scene points (sampled on the obstacles, then put in farthest-point order), tool points in the
TCP frame (FPS order), the target cloud and pose. What changes — robot and tool points — is a
fixed set of points in link frames moved by FK (:class:`ObservationBuilder`), batched and
differentiable in q. Every segment is kept in farthest-point order (the robot segment
interleaves the per-link FPS prefixes by rank), so PointNet++ centres are fixed prefixes of
the segments (:func:`elmp.policy.pointnet2.prefix_centres`) and no FPS runs per step.

``tool_points=False`` gives the bounding-box-tool observation: no tool points in the robot or
target cloud (the robot cloud then has all n_robot points on the links).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from elmp.policy.presets import ObservationPreset
from elmp.tools.tool import MAX_TOOL_SPHERES

if TYPE_CHECKING:  # (annotations only: the statics and the numpy policy need no torch)
    import torch

ROBOT, SCENE, TARGET = 0, 1, 2
SCENE_OVERSAMPLE = 2  # scene points are an FPS subset of this many times as many area samples


FPS_PREFIX = 512  # more than any segment's share of SA1 centres in either preset


def fps_order(
    points: np.ndarray, n: int | None = None, rng: np.random.Generator | None = None, n_fps: int = FPS_PREFIX
) -> np.ndarray:
    """``n`` (default all) of ``points``: the first ``n_fps`` a farthest-point sample, then others
    drawn at random (``rng``; in their given order without one).

    Only prefixes up to a segment's share of PointNet++ centres need farthest-point spread; an
    exact FPS over all points would cost O(N·n) for nothing."""
    n = len(points) if n is None else n
    m = min(n, n_fps, len(points))
    if m == 0:
        return points[:0]
    head = fps_indices(points, m)
    rest = np.ones(len(points), dtype=bool)
    rest[head] = False
    rest = np.flatnonzero(rest)
    rest = (rng.permutation(rest) if rng is not None else rest)[: n - m]
    return points[np.concatenate([head, rest])]


#: from this many points on, FPS runs as QuickFPS (fpsample's bucket_fps_kdline_sampling)
BUCKET_FPS_MIN = 2048


def fps_indices(points: np.ndarray, m: int) -> np.ndarray:
    """Indices of an exact farthest-point sample of ``m`` of ``points`` (in selection order).

    Large clouds use QuickFPS (kd-tree buckets): the same greedy sequence as the plain O(N·m) FPS
    from its first point, faster on clouds of thousands of points — but
    fpsample 1.0 does not honour its ``start_idx`` there, so the sample starts from a point of its
    choosing (deterministic for the same cloud) rather than from index 0. Smaller clouds (and any
    cloud where QuickFPS repeats an index, which happens with duplicate points) use the plain FPS
    from index 0."""
    import fpsample

    pts = np.ascontiguousarray(points, dtype=np.float32)
    if len(pts) >= BUCKET_FPS_MIN:
        h = min(5, max(3, int(np.log2(len(pts))) - 8))  # bucket height: 3 at 2048 points, 4 at 4096, 5 from 8192
        idx = fpsample.bucket_fps_kdline_sampling(pts, m, h=h, start_idx=0).astype(np.int64)
        if len(np.unique(idx)) == m:
            return idx
    return fpsample.fps_sampling(pts, m, start_idx=0).astype(np.int64)


def rank_interleave(counts) -> np.ndarray:
    """Order of concatenated groups (sizes ``counts``, each in FPS order) so that any prefix takes
    from every group in proportion to its size: sort by (rank within group) / (group size)."""
    keys = np.concatenate([(np.arange(c) + 0.5) / c for c in counts if c > 0]) if sum(counts) else np.zeros(0)
    return np.argsort(keys, kind="stable")


@dataclass
class Statics:
    """Per-problem constant parts of the observation (numpy, float32)."""

    scene: np.ndarray  # (n_scene, 3) world, FPS order
    tool_tcp: np.ndarray  # (n_tool, 3) TCP frame, FPS order (zeros without a tool)
    has_tool: bool
    target: np.ndarray  # (n_target, 3) world: gripper (+ tool) at the target TCP pose
    pose: np.ndarray  # (12,) target position + row-major rotation
    tool_box: np.ndarray  # (7,) [has tool, centre, half extents] TCP frame
    tool_spheres: np.ndarray  # (MAX_TOOL_SPHERES, 4) TCP frame, padding radius -FAR
    goal_q: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(7, np.float32))  # (dof,) rad
    has_scene: bool = True  # False: no obstacles and no cloud (``scene`` is then zeros, not points)


def target_tool_count(obs: ObservationPreset) -> int:
    """How many of the target cloud's points lie on the tool (when there is one)."""
    return max(1, obs.n_target // 4)


def goal_configuration(problem, model=None) -> np.ndarray:
    """The goal configuration a ``goal_q`` policy is conditioned on: the problem's
    ``goal_configuration`` when it has one (the classical baselines plan to the same), else the
    collision-free analytic IK solution of the target pose nearest the start (damped least
    squares when the analytic IK finds none). InputError ("target") when no solution exists."""
    if problem.goal_configuration is not None:
        return np.asarray(problem.goal_configuration, dtype=np.float64)
    from elmp.robot.ik import collision_free_goals
    from elmp.robot.model import robot_model
    from elmp.robot.sphere_checker import SphereChecker

    checker = SphereChecker(problem.scene, problem.tool)
    goals, _ = collision_free_goals(model or robot_model(), problem.target.matrix, problem.start, checker.valid_many)
    if not len(goals):
        from elmp.errors import InputError

        raise InputError(f"problem {problem.id}: no collision-free IK solution reaches the target pose", "target")
    return goals[0]


def problem_statics(
    problem,
    obs: ObservationPreset,
    rng: np.random.Generator,
    gripper_tcp: np.ndarray,
    tool_points: bool = True,
    goal_q: bool = False,
) -> Statics:
    """The constant parts of ``problem``'s observation; ``gripper_tcp`` (n_target, 3) is
    ``RobotSurface.gripper_points_tcp(n_target)``; ``goal_q``: fill ``Statics.goal_q`` with
    :func:`goal_configuration` (zeros otherwise)."""
    from elmp.geometry.primitives import FAR

    scene = problem.scene
    has_scene = bool(scene.obstacles) or scene.cloud is not None
    if has_scene:
        pts = fps_order(scene.sample_surface(SCENE_OVERSAMPLE * obs.n_scene, rng), obs.n_scene, rng)
    else:
        pts = np.zeros((obs.n_scene, 3))
    T = problem.target.matrix
    tool = problem.tool
    spheres = np.zeros((MAX_TOOL_SPHERES, 4))
    spheres[:, 3] = -FAR
    box = np.zeros(7)
    tool_tcp = np.zeros((obs.n_tool, 3))
    if tool is not None:
        tool_tcp = tool.surface_points(SCENE_OVERSAMPLE * obs.n_tool, seed=int(rng.integers(2**31)))
        tool_tcp = fps_order(tool_tcp, obs.n_tool, rng)
        spheres[: len(tool.spheres)] = tool.spheres
        c, h = tool.bounding_box
        box = np.concatenate([[1.0], c, h])
    if tool is not None and tool_points:
        n_tt = target_tool_count(obs)
        parts = [gripper_tcp[: obs.n_target - n_tt], tool_tcp[:n_tt]]
        local = np.concatenate(parts)[rank_interleave([len(p) for p in parts])]
    else:
        local = gripper_tcp
    target = local @ T[:3, :3].T + T[:3, 3]
    pose = np.concatenate([T[:3, 3], T[:3, :3].reshape(-1)])
    f32 = np.float32
    goal = goal_configuration(problem) if goal_q else np.zeros(len(problem.start))
    return Statics(
        pts.astype(f32), tool_tcp.astype(f32), tool is not None, target.astype(f32), pose.astype(f32),
        box.astype(f32), spheres.astype(f32), goal.astype(f32), has_scene,
    )  # fmt: skip


_FLAGS = ("has_tool", "has_scene")


def stack_statics(statics: list[Statics], device="cpu") -> dict[str, torch.Tensor]:
    """Batch a list of Statics into tensors (B, ...) keyed by field name."""
    import torch

    out = {}
    for name in Statics.__dataclass_fields__:
        vals = [getattr(s, name) for s in statics]
        out[name] = torch.as_tensor(np.array(vals) if name in _FLAGS else np.stack(vals), device=device)
    return out


class ObservationBuilder:
    """Builds batched observations from FK frames and stacked statics (torch, differentiable).

    ``model`` is a :class:`elmp.robot.model.RobotModel` (its dtype/device are used)."""

    def __init__(self, model, obs: ObservationPreset, tool_points: bool = True, goal_q: bool = False, limits=None):
        """``limits``: (lower, upper) (dof,) that map q to [−1, 1] (default: the model's joint
        limits; a checkpoint passes the limits it was trained with)."""
        import torch

        self.model, self.obs, self.tool_points, self.goal_q = model, obs, bool(tool_points), bool(goal_q)
        surf = model.surface
        t = {"dtype": model.dtype, "device": model.device}
        self.gripper_tcp = surf.gripper_points_tcp(obs.n_target)
        self._full = self._layout(surf, obs.n_robot, 0)
        self._arm = self._layout(surf, obs.n_robot - obs.n_tool, obs.n_tool)
        lo, hi = (model.lower, model.upper) if limits is None else (torch.as_tensor(np.asarray(x)) for x in limits)
        self._lo, self._span = lo.to(**t), (hi - lo).to(**t)
        classes = np.concatenate(
            [np.full(obs.n_robot, ROBOT), np.full(obs.n_scene, SCENE), np.full(obs.n_target, TARGET)]
        )
        self.classes = torch.as_tensor(classes, **t)  # (N,)

    @staticmethod
    def _layout(surf, n_links: int, n_tool: int):
        import torch

        counts = [int(c) for c in surf_allocation(surf, n_links)] + [n_tool]
        local, fidx = surf._selection(n_links, surf.links)
        order = torch.as_tensor(rank_interleave(counts), dtype=torch.long, device=local.device)
        return local, fidx, order

    @property
    def segments(self) -> tuple[int, int, int]:
        return self.obs.n_robot, self.obs.n_scene, self.obs.n_target

    def statics(self, problem, rng: np.random.Generator) -> Statics:
        return problem_statics(problem, self.obs, rng, self.gripper_tcp, self.tool_points, self.goal_q)

    def normalise(self, q: torch.Tensor) -> torch.Tensor:
        return 2 * (q - self._lo) / self._span - 1

    def robot_points(self, frames: torch.Tensor, tool_tcp: torch.Tensor, has_tool: torch.Tensor) -> torch.Tensor:
        """frames (B,F,4,4), tool_tcp (B,n_tool,3), has_tool (B,) bool -> (B, n_robot, 3) world,
        in the segment's interleaved FPS order."""
        import torch

        def links(layout):
            local, fidx, _ = layout
            T = frames[:, fidx]
            return (T[..., :3, :3] @ local[None, :, :, None])[..., 0] + T[..., :3, 3]

        full = links(self._full)[:, self._full[2]]
        if not self.tool_points or not bool(has_tool.any()):
            return full
        T = frames[:, self.model.tcp_index]
        tool_w = tool_tcp.to(frames.dtype) @ T[:, :3, :3].transpose(1, 2) + T[:, None, :3, 3]
        with_tool = torch.cat([links(self._arm), tool_w], 1)[:, self._arm[2]]
        return torch.where(has_tool[:, None, None], with_tool, full)

    def build(self, q: torch.Tensor, frames: torch.Tensor, st: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        """q (B,7), frames = FK(q) (B,F,4,4), st = stacked statics (B,...) -> policy input:
        points (B,N,4), q_norm (B,7), pose (B,12), tool_box (B,7), and goal_norm (B,7) from
        ``st["goal_q"]`` when the builder serves goal-configuration networks."""
        import torch

        dt = frames.dtype
        robot = self.robot_points(frames, st["tool_tcp"], st["has_tool"])
        xyz = torch.cat([robot, st["scene"].to(dt), st["target"].to(dt)], 1)
        cls = self.classes.to(dt).expand(xyz.shape[0], -1)[..., None]
        out = {
            "points": torch.cat([xyz, cls], -1),
            "q_norm": self.normalise(q),
            "pose": st["pose"].to(dt),
            "tool_box": st["tool_box"].to(dt),
        }
        if self.goal_q:
            out["goal_norm"] = self.normalise(st["goal_q"].to(dt))
        return out


def surf_allocation(surf, n: int) -> np.ndarray:
    """Per-link point counts of ``RobotSurface._selection(n)`` (by area, largest remainder)."""
    from elmp.robot.surface import allocate

    return allocate(n, np.array([surf.area[k] for k in surf.links]))
