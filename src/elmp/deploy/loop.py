"""The closed deployment loop, in simulated time.

:func:`run_closed_loop` runs one problem:

- **perception** at ``perception_hz`` (10 Hz): every camera renders the true world — scene, moving
  obstacles where they are at that time, the robot and its tool at the current q — (:mod:`.camera`),
  pixels at depth jumps dropped (flying pixels, :func:`elmp.deploy.camera.edge_filter`), the depth
  images back-projected and merged, the robot's own points removed (:mod:`.self_filter`), the cloud
  thinned on a voxel grid and resampled to the observation's ``n_scene`` points in farthest-point
  order (:func:`scene_cloud`, the layout of :class:`elmp.policy.observation.Statics`). Each cloud is
  a static snapshot used until the next;
- **policy** at ``policy_hz`` (30 Hz): the observation is built by the checkpoint's
  :class:`~elmp.policy.observation.ObservationBuilder` — robot and target points from the model,
  scene points from the latest cloud — the network predicts Δq, ``q_next = clamp(q + Δq)``, then
  (by default) the clearance projection of :mod:`elmp.policy.clearance` on the camera's cloud;
- **rate limit** (``rate_limit``, default on): the network was trained on steps 0.08 s apart
  (the protocol's waypoints), so at 30 Hz its step often asks for more than the joints' velocity
  limits allow in one period; the step is scaled down along its direction to what
  ``safety.velocity_scale`` × the datasheet limits allow (the next step re-plans from there).
  Without it the safety filter refuses such commands and the arm stalls on most steps;
- **safety** (:mod:`.safety`) approves ``q_next`` or holds position (the reason is logged on the
  ``elmp.deploy`` logger and kept in the result);
- **control**: ``waypoints_per_step`` (3) waypoints evenly interpolated from q to the command are sent
  to a :class:`PositionController` (here :class:`SimulatedController`, which reaches them exactly);
- the run stops when the TCP is within ``pos_tol`` (1 cm) and ``rot_tol_deg`` (15°) of the target, or
  after ``max_steps`` policy steps;
- **ground truth**: every executed waypoint is checked with the mesh-based checker
  (:func:`elmp.verification.collision.check_configurations`: link hulls + exact tool primitives)
  against the true scene *at that waypoint's time* (:func:`elmp.deploy.obstacles.scene_at`), env and
  self collisions separately. Success = reached and no collision.

Per-step latencies (``time.perf_counter``, seconds) are recorded for every stage: ``render``,
``self_filter``, ``resample``, ``perception`` (their sum, per frame), ``observation``, ``policy``,
``safety`` and ``step`` (observation + policy + safety, per policy step). Simulated time does not
wait for them. On a small CPU, run with ``numba.set_num_threads(1)`` beside
``torch.set_num_threads(1)``: the PointNet++ ball query is a numba ``prange`` kernel whose spinning
OpenMP workers otherwise slow every later torch op by a large factor on a loaded machine
(reports/house/README.md); the benchmark and ``elmp deploy`` do so, library code leaves the global
thread settings alone.

The self filter drops every point within its margin of the arm, obstacle points included; the safety
filter therefore keeps the arm at least that margin from every point it has seen (the default), so
approaching an obstacle never hides it. What the cameras do not see (the side of an obstacle the arm
occludes, anything out of view) the safety filter cannot stop: the ground truth counts those collisions.
"""

from __future__ import annotations

import abc
import logging
import math
import time
from collections import Counter
from dataclasses import dataclass, field, replace

import numpy as np
import torch

from elmp.deploy.camera import ROBOT_LABEL, CameraConfig, SimWorld, capture, default_cameras
from elmp.deploy.obstacles import MovingObstacle
from elmp.deploy.safety import OK, SafetyConfig, SafetyFilter
from elmp.deploy.self_filter import DEFAULT_MARGIN, SelfFilter
from elmp.errors import InputError
from elmp.geometry.cloud import as_cloud, voxel_downsample
from elmp.policy.checkpoint import load_policy
from elmp.protocol import MAX_STEPS, ORIENTATION_TOLERANCE_DEG, POSITION_TOLERANCE_M

log = logging.getLogger("elmp.deploy")

#: the voxel edge (m) the merged cloud is thinned on before resampling (camera clouds are much
#: denser near the cameras; the training clouds are uniform by area)
DEFAULT_VOXEL = 0.01
#: depth jump (m) between 4-neighbour pixels above which both are dropped (flying pixels)
DEFAULT_EDGE_THRESHOLD = 0.05
LATENCY_STAGES = ("render", "self_filter", "resample", "perception", "observation", "policy", "safety", "step")


# --------------------------------------------------------------------------- clouds
def scene_cloud(points, n: int, rng: np.random.Generator) -> np.ndarray:
    """Resample a cloud (N, 3) to exactly ``n`` points (n, 3) float32 in the layout of
    :attr:`elmp.policy.observation.Statics.scene`, as :func:`elmp.policy.observation.problem_statics`
    makes it from area samples: a random ``SCENE_OVERSAMPLE · n`` of the points, then a farthest-point
    prefix (``FPS_PREFIX``) and random points (:func:`elmp.policy.observation.fps_order`). With N < n
    every point is used and the rest are random repeats. Raises :class:`InputError` for an empty cloud."""
    from elmp.policy.observation import SCENE_OVERSAMPLE, fps_order

    p = as_cloud(points, "cloud", allow_empty=False)
    if len(p) > SCENE_OVERSAMPLE * n:
        p = p[rng.choice(len(p), SCENE_OVERSAMPLE * n, replace=False)]
    if len(p) >= n:
        out = fps_order(p, n, rng)
    else:
        head = fps_order(p, len(p), rng)
        out = np.concatenate([head, p[rng.integers(0, len(p), n - len(p))]])
    return out.astype(np.float32)


@dataclass
class Perception:
    """One perception frame: the scene cloud as the policy and the safety filter get it."""

    time: float
    cloud: np.ndarray  # (M, 3) self-filtered, voxel-thinned world points (the safety filter's cloud)
    scene: np.ndarray  # (n_scene, 3) float32 resampled (the observation's scene segment)
    n_raw: int  # back-projected points of all cameras
    n_filtered: int  # after removing the robot's points
    n_robot_raw: int  # ground truth: raw points whose pixel shows the robot or tool
    n_robot_left: int  # ground truth: of those, how many survived the self filter
    timings: dict = field(default_factory=dict)  # render, self_filter, resample (s)


def perceive(
    world: SimWorld,
    cameras,
    q,
    n_scene: int,
    self_filter: SelfFilter,
    rng: np.random.Generator,
    voxel: float = DEFAULT_VOXEL,
    edge_threshold: float | None = DEFAULT_EDGE_THRESHOLD,
) -> Perception:
    """Render every camera on ``world``'s current state (set it first), drop pixels at depth jumps
    (``edge_threshold`` m, None: keep them; :func:`elmp.deploy.camera.edge_filter`), back-project,
    remove the robot at q, thin and resample. Raises :class:`InputError` naming ``cloud`` when no scene
    point is left."""
    t0 = time.perf_counter()
    cap = capture(world, cameras, rng, edge_threshold)
    t1 = time.perf_counter()
    keep = self_filter.mask(cap.points, q) if len(cap.points) else np.zeros(0, dtype=bool)
    filtered = cap.points[keep]
    t2 = time.perf_counter()
    if len(filtered) == 0:
        raise InputError(f"no scene points left at t = {world.time:.3f} s ({len(cap.points)} raw, all on the robot "
                         "or none seen): point the cameras at the workspace", "cloud")  # fmt: skip
    thin = voxel_downsample(filtered, voxel, rng)
    scene = scene_cloud(thin, n_scene, rng)
    t3 = time.perf_counter()
    robot = cap.labels == ROBOT_LABEL
    return Perception(
        world.time, thin, scene, len(cap.points), int(keep.sum()), int(robot.sum()), int((robot & keep).sum()),
        {"render": t1 - t0, "self_filter": t2 - t1, "resample": t3 - t2},
    )  # fmt: skip


# --------------------------------------------------------------------------- control
class PositionController(abc.ABC):
    """A joint position controller (the interface a real robot's driver implements): :meth:`send`
    takes waypoints (K, dof) rad to be reached evenly over one control period; :attr:`q` is the
    measured configuration (dof,) rad."""

    q: np.ndarray

    @abc.abstractmethod
    def send(self, waypoints: np.ndarray) -> None:
        """Command the waypoints (K, dof) rad for the next control period."""


class SimulatedController(PositionController):
    """Tracks perfectly: after :meth:`send` the robot is at the last waypoint; every waypoint sent is
    kept in :attr:`executed` (the path the ground-truth check judges)."""

    def __init__(self, q0, dof: int | None = None):
        q0 = np.asarray(q0, dtype=np.float64).reshape(-1)
        if dof is None:
            from elmp.robot.description import default_robot

            dof = default_robot().dof
        if q0.shape != (dof,) or not np.all(np.isfinite(q0)):
            raise InputError(f"expected {dof} finite joint values, got {q0.tolist()}", "q0")
        self.dof = dof
        self.q = q0.copy()
        self.executed: list[np.ndarray] = [q0.copy()]

    def send(self, waypoints) -> None:
        w = np.asarray(waypoints, dtype=np.float64)
        if w.ndim != 2 or w.shape[1] != self.dof or len(w) == 0:
            raise InputError(f"expected (K, {self.dof}) waypoints, got shape {w.shape}", "waypoints")
        if not np.all(np.isfinite(w)):
            raise InputError("waypoints must be finite", "waypoints")
        self.executed.extend(w.copy())
        self.q = w[-1].copy()


def interpolate_command(q, command, k: int) -> np.ndarray:
    """(k, dof) waypoints ``q + (i / k)(command − q)``, i = 1..k (the last is the command)."""
    s = np.arange(1, k + 1, dtype=np.float64) / k
    return q[None] + s[:, None] * (np.asarray(command) - q)[None]


# --------------------------------------------------------------------------- results
@dataclass
class LoopEvent:
    """Something the loop logged: a safety hold (``reason`` one of :data:`elmp.deploy.safety.REASONS`)
    or ``empty_cloud`` (a perception frame without scene points; the last cloud is kept)."""

    step: int
    time: float  # s, simulated
    reason: str
    detail: str

    def to_dict(self) -> dict:
        return {"step": self.step, "time": self.time, "reason": self.reason, "detail": self.detail}


@dataclass
class DeployResult:
    """One closed-loop run. Arrays: ``configurations`` (n_steps + 1, dof) q at each policy step (start
    first); ``executed`` (K n_steps + 1, dof) every waypoint sent, with ``times`` (same length, s);
    ``env_hits`` / ``self_hits`` (same length) the mesh checker's verdict per executed waypoint;
    ``frame_times`` (n_frames,) s; ``cloud_sizes`` (n_frames, 3) raw / self-filtered / voxel-thinned
    points; ``robot_points`` (n_frames, 2) ground-truth robot points raw / left after the self
    filter; ``obstacle_positions`` (n_frames, n_moving, 3) m; ``latency`` stage -> (n,) seconds."""

    problem_id: str
    success: bool
    reached: bool
    env_collision: bool
    self_collision: bool
    first_collision_time: float | None
    position_error: float  # m, at the last configuration
    rotation_error_deg: float
    n_steps: int
    n_holds: int
    hold_reasons: dict
    events: list
    configurations: np.ndarray
    executed: np.ndarray
    times: np.ndarray
    env_hits: np.ndarray
    self_hits: np.ndarray
    frame_times: np.ndarray
    cloud_sizes: np.ndarray
    robot_points: np.ndarray
    obstacle_positions: np.ndarray
    latency: dict
    policy_hz: float
    perception_hz: float
    waypoints_per_step: int
    extras: dict = field(default_factory=dict)

    @property
    def collision(self) -> bool:
        return self.env_collision or self.self_collision

    @property
    def n_frames(self) -> int:
        return len(self.frame_times)

    @property
    def hold_rate(self) -> float:
        return self.n_holds / self.n_steps if self.n_steps else 0.0

    @property
    def sim_time_s(self) -> float:
        return self.n_steps / self.policy_hz

    def latency_summary(self) -> dict:
        """stage -> {"n", "mean_ms", "p95_ms", "max_ms"}."""
        return latency_summary(self.latency)

    def to_dict(self) -> dict:
        return {
            "problem_id": self.problem_id,
            "success": self.success,
            "reached": self.reached,
            "collision": self.collision,
            "env_collision": self.env_collision,
            "self_collision": self.self_collision,
            "first_collision_time": self.first_collision_time,
            "position_error": self.position_error,
            "rotation_error_deg": self.rotation_error_deg,
            "n_steps": self.n_steps,
            "n_holds": self.n_holds,
            "hold_rate": self.hold_rate,
            "hold_reasons": dict(self.hold_reasons),
            "events": [e.to_dict() for e in self.events],
            "n_frames": self.n_frames,
            "sim_time_s": self.sim_time_s,
            "policy_hz": self.policy_hz,
            "perception_hz": self.perception_hz,
            "configurations": self.configurations.tolist(),
            "latency": self.latency_summary(),
            **self.extras,
        }


def latency_summary(latency: dict) -> dict:
    out = {}
    for k, v in latency.items():
        a = np.asarray(v, dtype=np.float64)
        if len(a):
            out[k] = {"n": len(a), "mean_ms": 1e3 * float(a.mean()), "p95_ms": 1e3 * float(np.percentile(a, 95)),
                      "max_ms": 1e3 * float(a.max())}  # fmt: skip
    return out


# --------------------------------------------------------------------------- ground truth
def ground_truth_collisions(problem, executed, times, obstacles=(), checker=None) -> tuple[np.ndarray, np.ndarray]:
    """Mesh-check every executed waypoint (T, dof) of ``problem`` against the true scene at its time
    ``times`` (T,) s: -> env (T,) bool, self (T,) bool.

    The static scene (and self collision) is checked in one batch; each moving obstacle is checked at
    each waypoint's time against that waypoint."""
    from elmp.robot.mesh_checker import mesh_checker
    from elmp.types import Scene
    from elmp.verification.collision import check_configurations

    checker = checker or mesh_checker()
    env, slf, _ = check_configurations(problem, executed, checker)
    env = env.copy()
    obstacles = tuple(obstacles or ())
    if obstacles:
        times = np.asarray(times, dtype=np.float64)
        centres = np.stack([m.positions(times) for m in obstacles], 1)  # (T, n_moving, 3)
        for i, q in enumerate(np.asarray(executed)):
            scene = Scene(tuple(replace(m.primitive, center=tuple(centres[i, k].tolist()))
                                for k, m in enumerate(obstacles)))  # fmt: skip
            env[i] |= checker.check_many(q[None], scene, problem.tool, stop_at_first=True)[0].env
    return env, slf


# --------------------------------------------------------------------------- the loop
def _as_rate(v, where: str) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
        raise InputError(f"must be a positive rate in Hz, got {v!r}", where)
    return float(v)


def _as_count(v, where: str, minimum: int) -> int:
    if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < minimum:
        raise InputError(f"expected an integer >= {minimum}, got {v!r}", where)
    return int(v)


@torch.no_grad()
def run_closed_loop(
    checkpoint_or_policy,
    problem,
    camera_cfg: CameraConfig | tuple | list | None = None,
    obstacles: list[MovingObstacle] | tuple | None = None,
    policy_hz: float = 30.0,
    perception_hz: float = 10.0,
    max_steps: int = MAX_STEPS,
    seed: int = 0,
    safety: SafetyConfig | None = None,
    self_filter_margin: float = DEFAULT_MARGIN,
    voxel: float = DEFAULT_VOXEL,
    edge_threshold: float | None = DEFAULT_EDGE_THRESHOLD,
    waypoints_per_step: int = 3,
    pos_tol: float = POSITION_TOLERANCE_M,
    rot_tol_deg: float = ORIENTATION_TOLERANCE_DEG,
    controller: PositionController | None = None,
    world: SimWorld | None = None,
    checker=None,
    device="cpu",
    dtype=torch.float32,
    clearance=None,
    rate_limit: bool = True,
    homing=None,
) -> DeployResult:
    """Deploy a policy on ``problem`` (an :class:`elmp.types.Problem`) in closed loop; see the module
    docstring. ``camera_cfg``: one CameraConfig, several, or None (:func:`default_cameras`);
    ``obstacles``: scripted :class:`MovingObstacle` s added to the problem's scene; ``controller``: a
    PositionController whose ``q`` starts at ``problem.start`` (default a SimulatedController);
    ``world``: a :class:`SimWorld` to reuse (its problem is replaced); ``checker``: the mesh checker;
    ``clearance``: a :class:`~elmp.policy.clearance.ClearanceConfig` — each command is projected
    away from the latest camera cloud before the safety filter sees it (the projection's time
    counts in the ``policy`` latency; building its KD-tree once per frame is not timed); None: the
    network's command as it is. ``homing``: a :class:`~elmp.policy.config.HomingConfig` — within
    its radius of the target the step goes straight to the goal configuration (that of the real
    scene) instead of the network's (goal-configuration networks). ``rate_limit``: scale each step
    down to the velocity limits (see the module docstring; False: the safety filter holds such
    commands).
    ``safety`` defaults to :class:`SafetyConfig` with ``collision_margin = self_filter_margin``: the
    self filter drops every point within its margin of the arm (it cannot tell them from the arm's
    own), so an arm allowed closer than that to a seen obstacle would stop seeing it at the next frame.

    Raises :class:`InputError` for bad input: a start that is not finite or outside the joint
    limits (``problem.start[i]``), non-positive rates, an empty first cloud (``cloud``), a scene that
    is a point cloud (the cameras need primitives to render)."""
    from elmp.policy.observation import stack_statics
    from elmp.policy.rollout import pose_errors
    from elmp.policy.step import PolicyStep
    from elmp.types import Scene

    policy = load_policy(checkpoint_or_policy, device, dtype)
    builder = policy.builder
    model = builder.model
    robot = model.robot
    policy_hz = _as_rate(policy_hz, "policy_hz")
    perception_hz = _as_rate(perception_hz, "perception_hz")
    max_steps = _as_count(max_steps, "max_steps", 0)
    K = _as_count(waypoints_per_step, "waypoints_per_step", 1)
    cameras = default_cameras() if camera_cfg is None else (
        (camera_cfg,) if isinstance(camera_cfg, CameraConfig) else tuple(camera_cfg))  # fmt: skip
    if not cameras or not all(isinstance(c, CameraConfig) for c in cameras):
        raise InputError("expected one or more CameraConfig", "camera_cfg")
    obstacles = tuple(obstacles or ())
    if not all(isinstance(m, MovingObstacle) for m in obstacles):
        raise InputError("expected MovingObstacle values", "obstacles")
    if problem.scene.cloud is not None:  # the simulated cameras render primitives; a cloud would render as nothing
        raise InputError("deploy simulates depth cameras on a scene of primitives; a point-cloud scene cannot be "
                         "rendered (plan on it with elmp plan --scene-cloud)", "problem.scene.point_cloud")  # fmt: skip
    q0 = np.asarray(problem.start, dtype=np.float64)
    robot.check_within_limits(q0, "problem.start")

    rng = np.random.default_rng(seed)
    t_ = {"dtype": model.dtype, "device": model.device}
    # the observation's constant parts, with no scene: its points come from the camera only
    st = stack_statics([builder.statics(replace(problem, scene=Scene(())), rng)], device=model.device)
    ctx = None  # the policy's per-problem context, encoded again after each perception frame
    if builder.goal_q:  # the goal configuration of the real scene (the statics above know no obstacles)
        from elmp.policy.observation import goal_configuration

        try:
            st["goal_q"] = torch.as_tensor(goal_configuration(problem)[None], dtype=st["goal_q"].dtype)
        except InputError:  # no collision-free IK solution: the obstacle-free one, as before
            log.warning("problem %s: no collision-free IK solution reaches the target; the policy heads for one "
                        "that ignores the obstacles", problem.id)  # fmt: skip
    home_goal = None
    if homing is not None and homing.active and builder.goal_q:
        home_goal = st["goal_q"].to(**t_)
    policy_step = PolicyStep(policy, homing, home_goal)  # its projection: on each perception frame's cloud
    if clearance is not None and not clearance.active:
        clearance = None
    from elmp.policy.clearance import CLOUD_STREAM

    cloud_rng = np.random.default_rng([seed, CLOUD_STREAM])  # its own stream: the cameras' noise stays the same
    T_target = torch.as_tensor(problem.target.matrix[None], **t_)
    dt = 1.0 / policy_hz
    sfilter = SelfFilter(model, problem.tool, self_filter_margin)
    if safety is None:
        safety = SafetyConfig(collision_margin=float(self_filter_margin))
    elif safety.collision_margin < self_filter_margin:
        log.warning("safety collision_margin %.3f m < self-filter margin %.3f m: obstacles the arm gets closer "
                    "to than the self-filter margin vanish from the cloud", safety.collision_margin,
                    self_filter_margin)  # fmt: skip
    guard = SafetyFilter(model, dt, problem.tool, safety)
    own_world = world is None
    world = world or SimWorld(robot)
    world.set_problem(problem.scene, problem.tool, obstacles)
    controller = controller or SimulatedController(q0, robot.dof)
    if not np.allclose(controller.q, q0):
        raise InputError("the controller's configuration is not the problem's start", "controller")

    lat: dict[str, list] = {k: [] for k in LATENCY_STAGES}
    events: list[LoopEvent] = []
    reasons: Counter = Counter()
    frames_t, sizes, robot_pts, obst = [], [], [], []
    configs, times = [q0.copy()], [0.0]
    next_frame = 0.0
    step = 0
    reached = False
    try:
        q = q0.copy()
        for step in range(max_steps + 1):
            t = step * dt
            qt = torch.as_tensor(q[None], **t_)
            frames = model.frames(qt)
            dp, dr = pose_errors(model.tcp(frames), T_target)
            if float(dp[0]) < pos_tol and float(dr[0]) < rot_tol_deg:
                reached = True
                break
            if step == max_steps:
                break
            if t >= next_frame - 1e-9:  # a new perception frame at the current state
                world.set_state(q, t)
                try:
                    per = perceive(world, cameras, q, builder.obs.n_scene, sfilter, rng, voxel, edge_threshold)
                except InputError:
                    if not frames_t:
                        raise
                    per = None
                    events.append(LoopEvent(step, t, "empty_cloud", "no scene points; keeping the last cloud"))
                    log.warning("t=%.3f s: no scene points; keeping the last cloud", t)
                if per is not None:
                    st["scene"] = torch.as_tensor(per.scene[None], device=model.device)
                    st["has_scene"][:] = True
                    ctx = None  # a new cloud: the policy encodes it again (once per frame, not per step)
                    if clearance is not None:  # on the camera's whole cloud (up to cloud_points of it)
                        from elmp.policy.clearance import CloudClearance

                        pts = per.cloud
                        if clearance.cloud_points and len(pts) > clearance.cloud_points:
                            pts = pts[cloud_rng.choice(len(pts), clearance.cloud_points, replace=False)]
                        if clearance.cloud_points == 0:
                            pts = per.scene
                        cloud = torch.as_tensor(np.asarray(pts)[None])
                        policy_step.projection = CloudClearance(model, cloud, st["tool_spheres"], None, clearance,
                                                                T_target[:, :3, 3])  # fmt: skip
                    guard.set_cloud(per.cloud)
                    frames_t.append(t)
                    sizes.append((per.n_raw, per.n_filtered, len(per.cloud)))
                    robot_pts.append((per.n_robot_raw, per.n_robot_left))
                    obst.append([m.position(t) for m in obstacles])
                    for k, v in per.timings.items():
                        lat[k].append(v)
                    lat["perception"].append(sum(per.timings.values()))
                while next_frame <= t + 1e-9:  # the next frame's time (a camera faster than the policy skips)
                    next_frame += 1.0 / perception_hz
            t0 = time.perf_counter()
            if ctx is None:
                ctx = policy.context(st)
            t1 = time.perf_counter()
            q_next = policy_step.clamp(qt, policy_step.home(policy_step.delta(qt, frames, ctx), qt, dp))
            if bool(torch.isfinite(q_next).all()):  # (a bad command goes to the safety filter as it is)
                q_next = policy_step.project(q_next)
            q_next = q_next[0].cpu().numpy().astype(np.float64)
            if rate_limit:  # the joints' velocity limits over one period, along the step's direction
                over = float(np.max(np.abs(q_next - q) / guard.max_step))
                if over > 1.0 and np.isfinite(over):
                    q_next = q + (q_next - q) / (over * (1 + 1e-9))
            t2 = time.perf_counter()
            decision = guard.check(q, q_next)
            t3 = time.perf_counter()
            lat["observation"].append(t1 - t0)
            lat["policy"].append(t2 - t1)
            lat["safety"].append(t3 - t2)
            lat["step"].append(t3 - t0)
            if not decision.approved:
                reasons[decision.reason] += 1
                events.append(LoopEvent(step, t, decision.reason, decision.detail))
                log.info("t=%.3f s step %d: safety hold (%s): %s", t, step, decision.reason, decision.detail)
            controller.send(interpolate_command(q, decision.command, K))
            q = np.asarray(controller.q, dtype=np.float64).copy()
            configs.append(q.copy())
            times.extend(t + dt * np.arange(1, K + 1) / K)
    finally:
        if own_world:
            world.close()

    n_steps = len(configs) - 1
    executed = (np.asarray(controller.executed, dtype=np.float64) if isinstance(controller, SimulatedController)
                else interpolate_path(np.asarray(configs), K))  # fmt: skip
    times_a = np.asarray(times)
    env, slf = ground_truth_collisions(problem, executed, times_a, obstacles, checker)
    hit = env | slf
    n_holds = sum(reasons.values())
    return DeployResult(
        problem_id=problem.id,
        success=bool(reached and not hit.any()),
        reached=bool(reached),
        env_collision=bool(env.any()),
        self_collision=bool(slf.any()),
        first_collision_time=float(times_a[np.argmax(hit)]) if hit.any() else None,
        position_error=float(dp[0]),
        rotation_error_deg=float(dr[0]),
        n_steps=n_steps,
        n_holds=n_holds,
        hold_reasons={k: reasons[k] for k in sorted(reasons) if k != OK},
        events=events,
        configurations=np.asarray(configs),
        executed=executed,
        times=times_a,
        env_hits=env,
        self_hits=slf,
        frame_times=np.asarray(frames_t),
        cloud_sizes=np.asarray(sizes, dtype=np.int64).reshape(-1, 3),
        robot_points=np.asarray(robot_pts, dtype=np.int64).reshape(-1, 2),
        obstacle_positions=np.asarray(obst, dtype=np.float64).reshape(len(frames_t), len(obstacles), 3),
        latency={k: np.asarray(v) for k, v in lat.items()},
        policy_hz=policy_hz,
        perception_hz=perception_hz,
        waypoints_per_step=K,
    )


def interpolate_path(configs: np.ndarray, k: int) -> np.ndarray:
    """Policy-step configurations (T + 1, dof) -> the waypoints a K-waypoint controller executes
    (K T + 1, dof), for controllers that do not record what they were sent."""
    from elmp.verification.collision import interpolate

    return interpolate(configs, k)


# --------------------------------------------------------------------------- many problems, summaries
def crossing_obstacle(problem, model, rng: np.random.Generator, radius: float = 0.05, speed: float = 0.2,
                      amplitude: float = 0.35, checker=None) -> MovingObstacle:  # fmt: skip
    """A :func:`elmp.deploy.obstacles.crossing_sphere` sweeping across the straight line from the start's
    TCP to the target, starting clear of the robot at its start configuration (the sweep direction is
    flipped, then the amplitude grown, until the mesh checker finds the start free of it)."""
    from elmp.deploy.obstacles import crossing_sphere
    from elmp.robot.mesh_checker import mesh_checker
    from elmp.types import Scene

    checker = checker or mesh_checker()
    q0 = torch.as_tensor(np.asarray(problem.start)[None], dtype=model.dtype, device=model.device)
    p0 = model.tcp(model.frames(q0))[0, :3, 3].double().cpu().numpy()
    p1 = np.asarray(problem.target.position, dtype=np.float64)
    ball = None
    for k in range(8):
        ball = crossing_sphere(p0, p1, radius, speed, amplitude * (1 + 0.25 * (k // 2)), rng)
        if not checker.check(np.asarray(problem.start), Scene((ball.primitive_at(0.0),)), problem.tool).env:
            return ball
    return ball


@torch.no_grad()
def bare_policy_latency(policy, problem, n: int = 30, seed: int = 0) -> np.ndarray:
    """The baseline: (n,) seconds of one bare policy step — FK + :meth:`Policy.step` at the start
    configuration on the problem's sampled statics (encoded once), no perception, no safety filter."""
    from elmp.policy.observation import stack_statics

    policy = load_policy(policy)
    builder = policy.builder
    model = builder.model
    st = stack_statics([builder.statics(problem, np.random.default_rng(seed))], device=model.device)
    q = torch.as_tensor(np.asarray(problem.start)[None], dtype=model.dtype, device=model.device)
    ctx = policy.context(st)
    out = []
    for _ in range(n + 2):
        t0 = time.perf_counter()
        policy.step(q, model.frames(q), ctx)
        out.append(time.perf_counter() - t0)
    return np.asarray(out[2:])  # the first calls warm up allocators


def deploy_problems(policy, problems, moving: bool = False, camera_cfg=None, seed: int = 0, progress=None,
                    speed: float = 0.2, radius: float = 0.05, **kw) -> list[DeployResult]:  # fmt: skip
    """:func:`run_closed_loop` on each problem (one shared world), with a :func:`crossing_obstacle` of
    ``radius`` m at ``speed`` m/s when ``moving``. ``kw`` go to run_closed_loop; ``progress(i)`` is
    called after problem i."""
    from elmp.robot.mesh_checker import mesh_checker

    policy = load_policy(policy)
    checker = kw.pop("checker", None) or mesh_checker(policy.builder.model.robot)
    world = SimWorld(policy.builder.model.robot)
    out = []
    try:
        for i, p in enumerate(problems):
            rng = np.random.default_rng([seed, i])
            obst = [crossing_obstacle(p, policy.builder.model, rng, radius, speed, checker=checker)] if moving else None
            r = run_closed_loop(policy, p, camera_cfg, obst, seed=int(rng.integers(2**31)), world=world,
                                checker=checker, **kw)  # fmt: skip
            r.extras["moving"] = bool(moving)
            out.append(r)
            if progress is not None:
                progress(i + 1)
    finally:
        world.close()
    return out


def deployment_summary(results, baseline_s=None) -> dict:
    """Rates and latencies over runs: success, collision (env, self), reached, safety-filter hold rate
    (holds per policy step) and hold reasons, per-stage latency (mean / p95 ms over all steps or frames)
    and, with ``baseline_s`` (bare policy steps, s), each stage's mean relative to the bare step's."""
    results = list(results)
    n = len(results)

    def rate(f):
        return sum(bool(f(r)) for r in results) / n if n else None

    steps = sum(r.n_steps for r in results)
    reasons: Counter = Counter()
    for r in results:
        reasons.update(r.hold_reasons)
    lat = {k: np.concatenate([r.latency[k] for r in results]) if results else np.zeros(0) for k in LATENCY_STAGES}
    doc = {
        "n": n,
        "success": rate(lambda r: r.success),
        "reached": rate(lambda r: r.reached),
        "collision": rate(lambda r: r.collision),
        "env_collision": rate(lambda r: r.env_collision),
        "self_collision": rate(lambda r: r.self_collision),
        "hold_rate": sum(r.n_holds for r in results) / steps if steps else 0.0,
        "runs_with_holds": rate(lambda r: r.n_holds > 0),
        "hold_reasons": dict(sorted(reasons.items())),
        "steps": steps,
        "frames": sum(r.n_frames for r in results),
        "mean_position_error": float(np.mean([r.position_error for r in results])) if n else None,
        "latency": latency_summary(lat),
    }
    if baseline_s is not None and len(baseline_s):
        base = float(np.mean(baseline_s))
        doc["baseline"] = latency_summary({"bare_policy_step": np.asarray(baseline_s)})["bare_policy_step"]
        doc["relative_to_bare_step"] = {k: v["mean_ms"] / (1e3 * base) for k, v in doc["latency"].items()}
    return doc


def summary_text(docs: dict) -> str:
    """A plain-text table of :func:`deployment_summary` documents keyed by condition name."""

    def pct(v):
        return "   -" if v is None else f"{100 * v:5.1f}%"

    lines = [f"{'condition':<10} {'n':>3} {'success':>8} {'reached':>8} {'collide':>8} {'env':>7} {'self':>7} "
             f"{'holds/step':>10}  hold reasons"]  # fmt: skip
    for name, d in docs.items():
        reasons = ", ".join(f"{k} {v}" for k, v in d["hold_reasons"].items()) or "-"
        rates = f"{pct(d['success']):>8} {pct(d['reached']):>8} {pct(d['collision']):>8} "
        rates += f"{pct(d['env_collision']):>7} {pct(d['self_collision']):>7} {pct(d['hold_rate']):>10}"
        lines.append(f"{name:<10} {d['n']:>3} {rates}  {reasons}")
    lines.append("")
    names = list(docs)
    head = f"{'latency (ms)':<14}" + "".join(f"{n + ' mean':>14}{n + ' p95':>12}" for n in names)
    has_base = any("relative_to_bare_step" in d for d in docs.values())
    lines.append(head + ("   x bare step" if has_base else ""))
    for k in LATENCY_STAGES:
        row = f"{k:<14}"
        for n in names:
            v = docs[n]["latency"].get(k)
            row += f"{v['mean_ms']:>14.2f}{v['p95_ms']:>12.2f}" if v else f"{'-':>14}{'-':>12}"
        rel = [docs[n].get("relative_to_bare_step", {}).get(k) for n in names]
        if has_base:
            row += "   " + " / ".join("-" if x is None else f"{x:.2f}" for x in rel)
        lines.append(row)
    base = next((d["baseline"] for d in docs.values() if "baseline" in d), None)
    if base:
        lines.append(f"{'bare step':<14}{base['mean_ms']:>14.2f}{base['p95_ms']:>12.2f}   (observation + forward, "
                     "no perception, no safety: the baseline)")  # fmt: skip
    return "\n".join(lines)
