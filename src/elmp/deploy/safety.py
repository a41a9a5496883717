"""The safety filter between the policy and the position controller.

Given the current configuration ``q`` and the commanded next one ``q_next`` (one control period
``dt`` later), :meth:`SafetyFilter.check` approves the command or refuses it and *holds position*
(the command becomes ``q``). The checks, in this order (the first that fails names the reason):

1. ``non_finite`` — a NaN or infinite joint value in ``q_next``;
2. ``joint_limits`` — ``q_next`` outside the robot description's joint limits (the Franka datasheet
   values of :mod:`elmp.robot.description`);
3. ``velocity`` — ``|q_next − q| / dt`` above the description's ``velocity_limits`` (Panda
   datasheet: 2.175 rad/s for joints 1–4, 2.61 rad/s for 5–7) times ``velocity_scale``;
4. ``self_collision`` — a self-collision sphere pair of :class:`~elmp.robot.model.RobotModel`
   (non-adjacent links; the tool against the links it may not touch) closer than ``self_margin``;
5. ``collision`` — a robot or tool sphere closer than ``collision_margin`` to a point of the current
   scene cloud (``‖p − c‖ − r``, nearest point from a KD-tree built once per cloud).

Checks 4 and 5 run on ``path_checks`` configurations evenly spaced on the joint-space segment
``q → q_next`` (the last one is ``q_next``), i.e. on the waypoints the controller will execute. With
``allow_escape`` a command from a configuration that already violates a margin (e.g. an obstacle
moved into the arm) is approved when it strictly increases that clearance and keeps every checked
configuration at least as clear as ``q``: holding would leave the arm where it is in danger.

A bad *current* state (non-finite ``q``, wrong size) is not a command to refuse but bad input:
:class:`~elmp.errors.InputError` naming ``q``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import torch

from elmp.deploy.self_filter import as_joint_vector
from elmp.errors import InputError
from elmp.geometry.cloud import as_cloud

OK = "ok"
NON_FINITE = "non_finite"
JOINT_LIMITS = "joint_limits"
VELOCITY = "velocity"
SELF_COLLISION = "self_collision"
COLLISION = "collision"
REASONS = (OK, NON_FINITE, JOINT_LIMITS, VELOCITY, SELF_COLLISION, COLLISION)


@dataclass(frozen=True)
class SafetyConfig:
    """Thresholds of the safety filter (metres, fractions).

    ``velocity_scale``: the fraction of the datasheet velocity limits allowed (1.0 = the limits);
    ``collision_margin`` / ``self_margin``: the clearances (m) a checked configuration must keep
    to the cloud / between self pairs; ``check_self``: run check 4; ``path_checks``: configurations
    checked on ``q → q_next`` (>= 1); ``allow_escape``: see the module docstring; ``limit_tol``
    (rad): slack on the joint limits."""

    velocity_scale: float = 1.0
    collision_margin: float = 0.0
    self_margin: float = 0.0
    check_self: bool = True
    path_checks: int = 3
    allow_escape: bool = True
    limit_tol: float = 1e-6

    def __post_init__(self):
        for k in ("velocity_scale", "collision_margin", "self_margin", "limit_tol"):
            v = getattr(self, k)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise InputError(f"expected a finite number, got {v!r}", f"safety.{k}")
        if self.velocity_scale <= 0:
            raise InputError(f"must be positive, got {self.velocity_scale}", "safety.velocity_scale")
        if self.limit_tol < 0:
            raise InputError(f"must be non-negative, got {self.limit_tol}", "safety.limit_tol")
        if isinstance(self.path_checks, bool) or not isinstance(self.path_checks, int) or self.path_checks < 1:
            raise InputError(f"expected an integer >= 1, got {self.path_checks!r}", "safety.path_checks")


@dataclass(frozen=True)
class SafetyDecision:
    """The verdict on one command: ``command`` (dof,) is what to send — ``q_next`` when approved,
    else ``q`` (hold). ``clearance`` (m) is the smallest sphere-to-cloud clearance over the checked
    configurations (+inf when not checked or no cloud), ``self_clearance`` the same for self pairs."""

    approved: bool
    command: np.ndarray
    reason: str = OK
    detail: str = ""
    clearance: float = math.inf
    self_clearance: float = math.inf
    extras: dict = field(default_factory=dict, compare=False)

    @property
    def held(self) -> bool:
        return not self.approved


class SafetyFilter:
    """Checks commanded configurations against limits, velocities, self collision and a scene cloud.

    Parameters
    ----------
    model : RobotModel — kinematics, limits (its ``robot`` description), spheres.
    dt : float — the control period (s) a command is executed over (1 / policy rate).
    tool : Tool or None — the held tool (its spheres join the robot's).
    config : SafetyConfig
    cloud : (N, 3) array, optional — the scene cloud (world frame, robot points removed); see
        :meth:`set_cloud`.
    """

    def __init__(self, model, dt: float, tool=None, config: SafetyConfig | None = None, cloud=None):
        if isinstance(dt, bool) or not isinstance(dt, (int, float)) or not math.isfinite(dt) or dt <= 0:
            raise InputError(f"must be a positive number of seconds, got {dt!r}", "dt")
        self.model, self.dt = model, float(dt)
        self.config = config or SafetyConfig()
        robot = model.robot
        self.lower, self.upper = np.asarray(robot.lower, float), np.asarray(robot.upper, float)
        self.velocity_limits = np.asarray(robot.velocity_limits, float)
        self.max_step = self.velocity_limits * self.config.velocity_scale * self.dt  # (dof,) rad per period
        t = {"dtype": model.dtype, "device": model.device}
        self.tool_spheres = None if tool is None else torch.as_tensor(np.asarray(tool.spheres)[None], **t)
        self._tree = None
        self.n_cloud = 0
        if cloud is not None:
            self.set_cloud(cloud)

    # ------------------------------------------------------------------ the cloud
    def set_cloud(self, points) -> None:
        """Use this scene cloud (N, 3) m, world frame, for the collision check until the next call.
        An empty cloud means that nothing is known to be in the way (check 5 then passes)."""
        from scipy.spatial import cKDTree

        p = as_cloud(points, "cloud")
        self.n_cloud = len(p)
        self._tree = cKDTree(p) if len(p) else None

    @torch.no_grad()
    def clearances(self, qs) -> tuple[np.ndarray, np.ndarray]:
        """qs (K, dof) -> (cloud clearance (K,), self clearance (K,)) in metres: the smallest
        ``‖p − c‖ − r`` over spheres and cloud points, and the smallest self-pair distance
        (+inf where not computed)."""
        qs = np.atleast_2d(np.asarray(qs, dtype=np.float64))
        K = len(qs)
        frames = self.model.frames(torch.as_tensor(qs, dtype=self.model.dtype, device=self.model.device))
        ts = None if self.tool_spheres is None else self.tool_spheres.expand(K, -1, -1)
        env = np.full(K, np.inf)
        if self._tree is not None:
            c, r = self.model.all_spheres(frames, ts)
            d, _ = self._tree.query(c.reshape(-1, 3).cpu().numpy().astype(np.float64), k=1)
            env = (d.reshape(K, -1) - r.cpu().numpy()).min(1)
        slf = np.full(K, np.inf)
        if self.config.check_self:
            slf = self.model.self_distance(frames, ts).amin(1).cpu().numpy().astype(np.float64)
        return env, slf

    # ------------------------------------------------------------------ the verdict
    def check(self, q, q_next) -> SafetyDecision:
        """Approve ``q_next`` (dof,) from ``q`` (dof,), or hold at ``q``; see the module docstring."""
        cfg = self.config
        q = as_joint_vector(q, self.model, "q")
        try:
            qn = np.asarray(q_next, dtype=np.float64).reshape(-1)
        except (TypeError, ValueError) as e:
            raise InputError(f"expected {len(q)} joint values ({e})", "q_next") from None
        if qn.shape != q.shape:
            raise InputError(f"expected {len(q)} joint values, got {qn.size}", "q_next")
        names = self.model.robot.joint_names

        def hold(reason: str, detail: str, **kw) -> SafetyDecision:
            return SafetyDecision(False, q.copy(), reason, detail, **kw)

        bad = np.flatnonzero(~np.isfinite(qn))
        if len(bad):
            return hold(NON_FINITE, f"{names[bad[0]]} commanded {qn[bad[0]]}")
        out = (qn < self.lower - cfg.limit_tol) | (qn > self.upper + cfg.limit_tol)
        if out.any():
            j = int(np.argmax(out))
            return hold(
                JOINT_LIMITS, f"{names[j]} commanded {qn[j]:.4f} outside [{self.lower[j]:.4f}, {self.upper[j]:.4f}]"
            )
        step = np.abs(qn - q)
        over = step > self.max_step + 1e-12
        if over.any():
            j = int(np.argmax(step / self.max_step))
            return hold(
                VELOCITY,
                f"{names[j]} moves {step[j]:.4f} rad in {self.dt:.4f} s = {step[j] / self.dt:.3f} rad/s > "
                f"{self.velocity_limits[j] * cfg.velocity_scale:.3f} rad/s",
            )
        if not cfg.check_self and self._tree is None:
            return SafetyDecision(True, qn.copy(), OK)
        s = np.arange(1, cfg.path_checks + 1) / cfg.path_checks
        path = np.concatenate([q[None], q[None] + s[:, None] * (qn - q)[None]])  # (1 + path_checks, dof)
        env, slf = self.clearances(path)
        env0, slf0, env_p, slf_p = env[0], slf[0], env[1:], slf[1:]
        kw = {"clearance": float(env_p.min()), "self_clearance": float(slf_p.min())}

        def violated(c0, cp, margin) -> bool:
            if cp.min() >= margin:
                return False
            # escaping: already too close at q, and the command only ever moves away
            return not (cfg.allow_escape and c0 < margin and cp.min() >= c0 and cp[-1] > c0)

        if cfg.check_self and violated(slf0, slf_p, cfg.self_margin):
            k = int(np.argmin(slf_p))
            return hold(SELF_COLLISION, f"self clearance {slf_p[k]:.4f} m < {cfg.self_margin:.4f} m at waypoint "
                        f"{k + 1}/{cfg.path_checks}", **kw)  # fmt: skip
        if self._tree is not None and violated(env0, env_p, cfg.collision_margin):
            k = int(np.argmin(env_p))
            return hold(COLLISION, f"cloud clearance {env_p[k]:.4f} m < {cfg.collision_margin:.4f} m at waypoint "
                        f"{k + 1}/{cfg.path_checks} ({self.n_cloud} cloud points)", **kw)  # fmt: skip
        return SafetyDecision(True, qn.copy(), OK, "", **kw)
