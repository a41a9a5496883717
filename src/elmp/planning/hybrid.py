"""``hybrid``, the default planner: the learned policy proposes, a classical planner finishes
what it does not solve — every answer verified by the continuous check; optionally verification
selects among more rollouts and the trajectory optimizer refines before the classical planner.

By default the policy's own rollout is judged, and when it fails RRTConnect plans the problem
(``n_rollouts=1, refine=False``): the stages between them — more rollouts to select from, then
refinement — solved nothing on the benchmark sets that RRTConnect did not, at seconds per problem
(measured in ``reports/speed``). ``HybridConfig(n_rollouts=8, refine=True)`` runs them.

Per problem, within ``time_limit`` seconds (stages are skipped once it is spent):

0. *Checks*: the start must be free under the mesh checker (else ``start_invalid``); the goal
   configurations are the collision-free IK solutions of the target nearest the start (none:
   ``unreachable_target``).
1. *Policy* (``stage = "policy"`` / ``"selection"``): the clean rollout to the first goal
   configuration alone first (the policy's own answer, which most problems take), verified; when
   it fails, ``n_rollouts`` closed-loop rollouts in one
   batch (each step followed by the clearance projection of :mod:`elmp.policy.clearance`; the
   last centimetres a straight approach to the goal configuration) — one
   clean rollout towards each of up to ``n_goals`` goal configurations (a goal-q network is
   conditioned on it), the rest with Gaussian action noise (Neural MP's test-time
   selection). Rollouts that reached the target are screened by the sphere model, then up to
   ``max_verified`` of them are mesh-verified, best first; the first that passes is returned
   ("policy" when it is the first clean rollout, "selection" otherwise).
2. *Refinement* (``"refine"``): the trajectory optimizer with the best rollout as one of its
   seeds (:func:`elmp.planning.optimizer.plan` ``init``), a short budget, then verified.
3. *Fallback* (``"fallback"``): RRTConnect (or ``fallback``) on what is left, all remaining
   problems in one pool of worker processes, each result verified; while time is left, up to
   :data:`FALLBACK_ROUNDS` runs with new seeds for those it found no path for (each run has its
   own rescue at a smaller margin, :func:`elmp.planning.classical.rescue_margin`).

A problem no stage solved is a run without a trajectory whose status is the last stage's reason.
Times: ``planning_time_s`` is the problem's own time through every stage it used, verification
included (a global planner: the first action is the verified path, so the cold start is the
same); ``extras["stage_time_s"]`` splits it. Planned through :func:`elmp.api.plan_and_finish`
(``elmp.plan``, ``elmp plan``, ``elmp serve``), a verified success is also timed while it is
verified (:mod:`elmp.planning.timing_worker`), inside the stage that found it.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass

import numpy as np

from elmp.errors import InputError
from elmp.planning.base import GLOBAL, Planner, as_problems, check_workers, no_trajectory, problem_indices, task_seed
from elmp.policy.config import ClearanceConfig, HomingConfig
from elmp.protocol import DT, MAX_STEPS
from elmp.types import PlanStatus, Problem, Trajectory
from elmp.verification.verify import verify

STAGES = ("policy", "selection", "refine", "fallback")
#: RRTConnect runs at most per problem in the fallback stage (each up to 5 s, within time_limit),
#: and the least time a further run is started with
FALLBACK_ROUNDS = 4
MIN_FALLBACK_S = 1.0


@dataclass(frozen=True)
class HybridConfig:
    #: policy proposals per problem: the clean rollout first, then (when it fails and this is > 1)
    #: all of them as one batch for the selection stage
    n_rollouts: int = 1
    n_goals: int = 4  # distinct IK goal configurations the clean rollouts head for
    action_noise: float = 0.5  # std of the perturbed rollouts' action noise, in units of the action scale
    max_steps: int = MAX_STEPS  # rollout step cap
    #: the first rollout stops once no joint has moved ``stall_rad`` in ``stall_steps`` steps while
    #: the TCP is over ``stall_m`` from the target (pinned against an obstacle: the fallback starts
    #: at once instead of after the step cap; :func:`elmp.policy.rollout.rollout` ``stall``;
    #: the thresholds from rollouts that reached and that did not, ``reports/speed``); 0: never
    stall_steps: int = 15
    stall_rad: float = 0.01
    stall_m: float = 0.05
    max_verified: int = 3  # rollouts mesh-checked per problem, best first
    refine: bool = False  # the optimizer seeded by the best rollout before the fallback
    refine_iterations: int = 100
    refine_time_s: float = 3.0
    fallback: str | None = "rrtconnect"  # an OMPL planner, or None
    time_limit: float = 20.0  # s per problem, all stages
    approach_m: float = 0.05  # near-contact goals: the pre-goal backs the TCP off this far along its z axis
    dt: float = DT  # time step of the rollouts' waypoints
    clearance: ClearanceConfig | None = ClearanceConfig()  # the rollouts' clearance projection (None: off)
    homing: HomingConfig | None = HomingConfig()  # the rollouts' final approach to their goal (None: off)

    def __post_init__(self):
        for k in ("n_rollouts", "n_goals", "max_steps", "max_verified", "refine_iterations"):
            v = getattr(self, k)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
                raise InputError(f"expected an integer >= 1, got {v!r}", k)
        if isinstance(self.stall_steps, bool) or not isinstance(self.stall_steps, (int, np.integer)) or \
                self.stall_steps < 0:  # fmt: skip
            raise InputError(f"expected an integer >= 0, got {self.stall_steps!r}", "stall_steps")
        for k in ("refine_time_s", "time_limit", "dt", "approach_m", "stall_rad", "stall_m"):
            v = getattr(self, k)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not np.isfinite(v) or v <= 0:
                raise InputError(f"must be a positive number, got {v!r}", k)
        if not (np.isfinite(self.action_noise) and self.action_noise >= 0):
            raise InputError(f"must be >= 0, got {self.action_noise!r}", "action_noise")
        from elmp.planning.classical import OMPL_NAMES

        if self.clearance is not None and not isinstance(self.clearance, ClearanceConfig):
            raise InputError(f"expected a ClearanceConfig or None, got {type(self.clearance).__name__}", "clearance")
        if self.homing is not None and not isinstance(self.homing, HomingConfig):
            raise InputError(f"expected a HomingConfig or None, got {type(self.homing).__name__}", "homing")
        if self.fallback is not None and self.fallback not in OMPL_NAMES:
            raise InputError(f"unknown fallback {self.fallback!r}; known: {list(OMPL_NAMES)} or none", "fallback")


_FROM_CFG = object()  # HybridPlanner's clearance / homing: take them from its HybridConfig


class HybridPlanner(Planner):
    """See the module docstring. ``checkpoint``: the policy (default: the shipped model);
    ``threads``: torch (and numba) threads while planning, restored afterwards (None: the
    process's setting). The hybrid plans one problem at a time, its tensors a batch of at most
    ``n_rollouts`` configurations: a second thread only spins on them (``reports/speed``), hence 1."""

    kind = GLOBAL

    def __init__(self, checkpoint=None, cfg: HybridConfig | None = None, workers: int = 1,
                 threads: int | None = 1, time_limit: float | None = None, device: str = "cpu",
                 name: str = "hybrid", clearance=_FROM_CFG, homing=_FROM_CFG, compile: bool = False):  # fmt: skip
        from elmp.policy.checkpoint import check_robot, load_checkpoint

        cfg = cfg or HybridConfig()
        if time_limit is not None:
            cfg = dataclasses.replace(cfg, time_limit=time_limit)
        if clearance is not _FROM_CFG:  # None: off, as for the policy planner
            cfg = dataclasses.replace(cfg, clearance=clearance)
        if homing is not _FROM_CFG:
            cfg = dataclasses.replace(cfg, homing=homing)
        self.cfg, self.name = cfg, name
        self.workers = check_workers(workers)
        if threads is not None:
            check_workers(threads)
        self.threads, self.device = threads, device
        if checkpoint is None:
            from elmp.checkpoints import default_checkpoint

            checkpoint = default_checkpoint()
        self.path = checkpoint if isinstance(checkpoint, str) else None
        self.compiled = bool(compile)
        from elmp.policy.bundle import bundle_info, load_bundle, numpy_policy_of

        # the numpy policy (elmp.policy.bundle): a local network on the CPU plans without torch
        numpy = self.path is not None and device == "cpu" and not self.compiled
        self._numpy = load_bundle(self.path) if numpy else None
        self._policy = None
        if self._numpy is not None:
            check_robot({"robot": self._numpy.info.get("robot", "panda")})
        else:
            ck = load_checkpoint(checkpoint, map_location=device) if isinstance(checkpoint, str) else checkpoint
            if isinstance(ck, dict):
                check_robot(ck)
            self._load_torch(ck)
            self._numpy = numpy_policy_of(self._policy, self.path, ck) if numpy else None
        if self.compiled:  # the policy step's no-gradient path in compiled kernels (elmp.policy.networks)
            from elmp.policy.networks import compile_policy

            compile_policy(self.policy.net, self.policy.builder)
        meta = self._numpy.info if self._numpy is not None else bundle_info(ck)
        self.info = {"checkpoint": self.path, "stage": meta["stage"], "step": meta["step"],
                     "network_kind": meta["network_kind"], "compiled": self.compiled}  # fmt: skip

    def _load_torch(self, ck) -> None:
        from elmp.policy.checkpoint import load_policy

        try:
            self._policy = load_policy(ck, device=self.device)
        except (KeyError, TypeError, RuntimeError) as e:
            raise InputError(f"cannot restore a policy from it ({type(e).__name__}: {e})", "checkpoint") from e

    @property
    def policy(self):
        """The torch :class:`~elmp.policy.networks.Policy` (loaded from the checkpoint file on
        first use when the numpy policy planned without it): for what the numpy path does not do
        (noisy rollouts)."""
        if self._policy is None:
            from elmp.policy.checkpoint import load_checkpoint

            self._load_torch(load_checkpoint(self.path, map_location=self.device))
        return self._policy

    @policy.setter
    def policy(self, policy) -> None:
        """Plan with another (torch) policy: the numpy policy, the checkpoint's, is dropped."""
        self._policy, self._numpy = policy, None

    @property
    def model(self):
        """The robot model of the policy (the numpy policy's tables, which build the torch model
        only when a stage needs it)."""
        return self._numpy.model if self._numpy is not None else self._policy.model

    def config(self) -> dict:
        d = dataclasses.asdict(self.cfg)  # (a ClearanceConfig inside becomes its dict)
        d.update(name=self.name, workers=self.workers, threads=self.threads, policy=self.info)
        return d

    # ------------------------------------------------------------------ stages
    def _goals(self, p: Problem) -> np.ndarray:
        from elmp.robot.ik import collision_free_goals
        from elmp.robot.sphere_checker import SphereChecker
        from elmp.verification.collision import check_configurations

        if p.goal_configuration is not None:
            g = np.asarray(p.goal_configuration, dtype=np.float64)[None]
            env, slf, _ = check_configurations(p, g)
            if not (env[0] or slf[0]):
                return g
            # the given goal configuration collides: other IK solutions of the target may not
        checker = SphereChecker(p.scene, p.tool, env_margin=0.0)
        goals, _ = collision_free_goals(self.model, p.target.matrix, p.start, checker.valid_many,
                                        n_goals=self.cfg.n_goals)  # fmt: skip
        if not len(goals):  # near contact: the sphere model is conservative; the mesh checker decides
            from elmp.planning.approach import mesh_valid_goals

            goals = mesh_valid_goals(p, self.model, self.cfg.n_goals)
        return goals

    def _propose(self, p: Problem, goals: np.ndarray, seed: int, first_only: bool = False):
        """The K rollouts of the policy on ``p`` in one batch -> RolloutResult; ``first_only``: the
        first alone (the clean rollout to the first goal, the policy's own answer — the one that
        is judged first, and that most problems take)."""
        from elmp.policy.clearance import clearance_clouds_np
        from elmp.policy.rollout import rollout, rollout_numpy

        K = self.cfg.n_rollouts
        noise = np.array([0.0 if k < min(len(goals), K) else self.cfg.action_noise for k in range(K)])
        if first_only:
            K, noise = 1, noise[:1]
        numpy = self._numpy is not None and not noise.any()  # (noisy rollouts: the torch policy's random stream)
        builder = self._numpy.builder if numpy else self.policy.builder
        base = builder.statics(dataclasses.replace(p, goal_configuration=tuple(goals[0])), np.random.default_rng(seed))
        rows = [dataclasses.replace(base, goal_q=goals[k % len(goals)].astype(np.float32)) for k in range(K)]
        clouds, clear = None, self.cfg.clearance
        if clear is not None and clear.active and clear.cloud_points > 0:  # one cloud, shared by the K rollouts
            one = clearance_clouds_np([p], clear.cloud_points, [seed])
            clouds = {k: np.broadcast_to(v, (K, *v.shape[1:])) for k, v in one.items()}
        c = self.cfg
        stall = (c.stall_steps, c.stall_rad, c.stall_m) if first_only and c.stall_steps > 0 else None
        if numpy:
            return rollout_numpy(self._numpy, [p] * K, rows, c.max_steps, clearance=clear, clearance_clouds=clouds,
                                 homing=c.homing, stall=stall)  # fmt: skip
        import torch

        from elmp.policy.observation import stack_statics

        st = stack_statics(rows, device=self.policy.model.device)
        if clouds is not None:
            clouds = {k: torch.as_tensor(np.array(v[:1])).expand(K, *v.shape[1:]) for k, v in clouds.items()}
        return rollout(self.policy.net, builder, [p] * K, c.max_steps, statics=st, action_noise=noise,
                       noise_seed=seed, clearance=clear, clearance_clouds=clouds, homing=c.homing,
                       stall=stall)  # fmt: skip

    def _verify(self, p: Problem, tr: Trajectory, checker, scales: dict | None) -> Trajectory:
        """``tr`` verified (:func:`~elmp.verification.verify.verify`) and, with ``scales``
        (velocity / acceleration scaling) and a verified success, timed at them — the timing on
        the timing worker while the check runs (:mod:`elmp.planning.timing_worker`)."""
        if scales is None:
            return verify(p, tr, checker)[0]
        from elmp.planning.timing_worker import start_timing
        from elmp.timing import with_timing
        from elmp.verification.verify import prepared

        tr = prepared(p, tr, checker.robot)
        pending = start_timing(tr.configurations, checker.robot, **scales)
        v, _ = verify(p, tr, checker, is_prepared=True)
        if v.status is not PlanStatus.OK:
            pending.cancel()
            return v
        return with_timing(v, checker.robot, **scales, timed=pending.result())

    def _select(self, p: Problem, r, checker, skip_first: bool = False, scales: dict | None = None):
        """Mesh-verify the reached rollouts, best first -> (index, verified Trajectory) or (None, best
        index); ``skip_first``: rollout 0 was judged already (and failed)."""
        from elmp.policy.rollout import sphere_collisions
        from elmp.robot.sphere_checker import SphereChecker

        reached = np.flatnonzero(r.reached)
        # (the sphere check only orders several reached rollouts; one is judged by the mesh check alone)
        col = sphere_collisions(self.model, [p] * len(reached), [r.configurations[k] for k in reached]) \
            if len(reached) > 1 else np.zeros(len(reached), bool)  # fmt: skip
        lengths = [len(r.configurations[k]) for k in reached]
        order = [reached[i] for i in np.lexsort((lengths, col))]  # sphere-free first, then shorter
        if 0 in order:  # the policy's own answer (the clean rollout to the first goal) is judged first
            order.remove(0)
            order.insert(0, 0)
        checked = [k for k in order if not (skip_first and k == 0)]
        cloud = p.scene.cloud
        margin = None if cloud is None else SphereChecker(p.scene, p.tool, env_margin=cloud.radius)
        for k in checked[: self.cfg.max_verified]:
            # on a cloud, a rollout must also keep one point radius more than the cloud check asks:
            # a policy grazes surfaces, and a graze shallower than the cloud's gaps is unseen by it
            if margin is not None and not margin.path_valid(r.configurations[k]):
                continue
            tr = self._verify(p, self._trajectory(p, r.configurations[k], self.cfg.dt), checker, scales)
            if tr.status is PlanStatus.OK:
                return int(k), tr
        # the rollout to refine: a reached one that looked free, else the one that ended nearest
        best = int(order[0]) if len(order) else int(np.argmin(r.position_error))
        return None, best

    def _trajectory(self, p: Problem, q, dt: float, **extras) -> Trajectory:
        return Trajectory(problem_id=p.id, configurations=np.asarray(q, dtype=np.float64), dt=float(dt),
                          planner=self.name, extras={"success": True, "reason": "ok", "has_trajectory": True,
                                                     **extras})  # fmt: skip

    def _refine(self, p: Problem, init: np.ndarray, budget: float, seed: int, checker, approach=None,
                scales: dict | None = None):  # fmt: skip
        from elmp.planning.optimizer import OptimizerConfig, plan

        cfg = OptimizerConfig(iterations=self.cfg.refine_iterations, time_budget_s=max(budget, 0.1))
        target = p if approach is None else approach[0]
        out = plan(target, cfg, seed, init=init)
        if not out.planner_success:
            return None, out.planner_reason
        q = out.configurations if approach is None else np.concatenate([out.configurations, approach[1]])
        tr = self._verify(p, self._trajectory(p, q, out.dt, approach=approach is not None), checker, scales)
        return (tr if tr.status is PlanStatus.OK else None), str(tr.status)

    # ------------------------------------------------------------------ planning
    #: plan_many takes ``timing`` (see there): api.plan_and_finish lets it time while it verifies
    times_while_verifying = True

    def plan_many(self, problems, seed=0, workers=None, progress=None, indices=None,
                  timing: list[dict] | None = None) -> list[Trajectory]:  # fmt: skip
        """Plan ``problems`` (see the class); ``timing``: per problem, the velocity / acceleration
        scales (``{"velocity_scale": .., "acceleration_scale": ..}``) to time each verified success
        at — timed while it is verified (:meth:`_verify`), the timing in its extras
        (:func:`elmp.timing.with_timing`); None: untimed (:func:`elmp.api.finish` times them)."""
        from elmp.robot.description import robot_for, use_robot
        from elmp.robot.mesh_checker import mesh_checker
        from elmp.runtime import torch_threads
        from elmp.verification.collision import check_configurations

        problems = as_problems(problems)
        idx = problem_indices(indices, len(problems))
        workers = self.workers if workers is None else check_workers(workers)
        seeds = [task_seed(seed, i) for i in idx]
        checker = mesh_checker()
        out: list[Trajectory | None] = [None] * len(problems)
        spent = np.zeros(len(problems))
        stage_t = [dict.fromkeys(("checks", "policy", "refine", "fallback"), 0.0) for _ in problems]
        info = [{} for _ in problems]
        pending: list[int] = []  # problems left for the fallback
        approach: dict = {}  # near-contact problems: (pre-goal problem, tail)
        done = 0
        with torch_threads(self.threads):
            for j, (p, s) in enumerate(zip(problems, seeds)):
                with use_robot(robot_for(p)):  # (a problem's own gripper opening)
                    t0 = time.perf_counter()
                    info[j] = {"seed": s, "index": idx[j]}
                    env, slf, _ = check_configurations(p, np.asarray(p.start, dtype=np.float64)[None], checker)
                    goals = self._goals(p) if not (env[0] or slf[0]) else None
                    stage_t[j]["checks"] = time.perf_counter() - t0
                    if goals is None or not len(goals):
                        reason = "start_invalid" if goals is None else (
                            "goal_invalid" if p.goal_configuration is not None else "unreachable_target")  # fmt: skip
                        spent[j] = time.perf_counter() - t0
                        out[j] = no_trajectory(p, self.name, reason, spent[j], **info[j])
                    else:
                        t1 = time.perf_counter()
                        r = self._propose(p, goals, s, first_only=True)  # most problems take the first
                        sc = None if timing is None else timing[j]
                        k, sel = self._select(p, r, checker, scales=sc)
                        if k is None and self.cfg.n_rollouts > 1:  # then all K (the first not judged again)
                            r = self._propose(p, goals, s)
                            k, sel = self._select(p, r, checker, skip_first=True, scales=sc)
                        stage_t[j]["policy"] = time.perf_counter() - t1
                        info[j].update(
                            n_rollouts=self.cfg.n_rollouts, n_reached=int(r.reached.sum()), n_goals=len(goals)
                        )
                        if k is not None:
                            info[j]["stage"] = "policy" if k == 0 else "selection"
                            out[j] = sel
                        else:
                            from elmp.planning.approach import approach as near_contact_approach

                            approach[j] = near_contact_approach(p, goals[0], self.model, self.cfg.approach_m)
                            info[j]["near_contact"] = approach[j] is not None
                        if out[j] is None and self.cfg.refine and time.perf_counter() - t0 < self.cfg.time_limit:
                            t2 = time.perf_counter()
                            budget = min(self.cfg.refine_time_s, self.cfg.time_limit - (t2 - t0))
                            tr, why = self._refine(p, r.configurations[sel], budget, s, checker, approach[j], sc)
                            stage_t[j]["refine"] = time.perf_counter() - t2
                            info[j]["refine_reason"] = why
                            if tr is not None:
                                info[j]["stage"] = "refine"
                                out[j] = tr
                        spent[j] = time.perf_counter() - t0
                        if out[j] is None:
                            pending.append(j)
                if out[j] is not None:
                    done += 1
                    if progress is not None:
                        progress(done)
        if pending and self.cfg.fallback is not None:
            self._fallback(problems, idx, pending, spent, stage_t, info, out, seed, workers, checker, approach, timing)
        for j in pending:
            if out[j] is None:
                reason = info[j].get("fallback_reason") or info[j].get("refine_reason") or "no_solution"
                out[j] = no_trajectory(problems[j], self.name, reason, spent[j], **info[j])
        result = []
        for j, tr in enumerate(out):
            if not tr.verified:  # a run without a path: its status from the reason
                tr, _ = verify(problems[j], tr, checker)
            ex = dict(tr.extras, **{k: v for k, v in info[j].items() if k not in tr.extras})
            ex["stage_time_s"] = {k: round(v, 6) for k, v in stage_t[j].items()}
            ex.setdefault("stage", None)
            result.append(dataclasses.replace(tr, planner=self.name, planning_time_s=float(spent[j]),
                                              first_action_time_s=float(spent[j]), extras=ex))  # fmt: skip
        if progress is not None and pending:
            progress(len(problems))
        return result

    def _fallback(self, problems, idx, pending, spent, stage_t, info, out, seed, workers, checker, approach,
                  timing=None) -> None:  # fmt: skip
        """RRTConnect on what the policy stages left, within the time limit: one run per problem
        (up to its 5 s), then, while time is left, new runs (new seeds) for the problems it found
        no path for -- a narrow passage is a matter of luck per run."""
        from elmp.planning.classical import OMPL_TIME_LIMITS, OMPLPlanner

        left = [j for j in pending if spent[j] < self.cfg.time_limit]
        for j in pending:
            if j not in left:
                info[j]["fallback_reason"] = "timeout"
        for rnd in range(FALLBACK_ROUNDS):
            if not left:
                return
            budget = min(OMPL_TIME_LIMITS[self.cfg.fallback], self.cfg.time_limit - min(spent[j] for j in left))
            if rnd and budget < MIN_FALLBACK_S:
                return
            planner = OMPLPlanner(self.cfg.fallback, time_limit=max(budget, MIN_FALLBACK_S), workers=workers)
            targets = [approach[j][0] if approach.get(j) else problems[j] for j in left]
            res = planner.plan_many(targets, seed=seed + 7919 * rnd, indices=[idx[j] for j in left])
            for j, tr in zip(left, res):
                t0 = time.perf_counter()
                stage_t[j]["fallback"] = stage_t[j].get("fallback", 0.0) + float(tr.planning_time_s or 0.0)
                info[j]["fallback_runs"] = rnd + 1
                if tr.planned:
                    q = tr.configurations
                    if approach.get(j):
                        q = np.concatenate([q, approach[j][1]])
                    v = self._trajectory(problems[j], q, tr.dt, approach=bool(approach.get(j)))
                    v = self._verify(problems[j], v, checker, None if timing is None else timing[j])
                    if v.status is PlanStatus.OK:
                        info[j]["stage"] = "fallback"
                        info[j].pop("fallback_reason", None)
                        for k in ("planning_env_margin", "rescue", "departure"):
                            if k in tr.extras:
                                info[j][k] = tr.extras[k]
                        out[j] = v
                    else:
                        info[j]["fallback_reason"] = str(v.status)
                else:
                    info[j]["fallback_reason"] = tr.planner_reason
                spent[j] += float(tr.planning_time_s or 0.0) + (time.perf_counter() - t0)
            left = [j for j in left if out[j] is None and info[j].get("fallback_reason") == "no_solution"
                    and spent[j] < self.cfg.time_limit - MIN_FALLBACK_S]  # fmt: skip
