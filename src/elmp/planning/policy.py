"""The learned policy as a planner: :class:`PolicyPlanner` rolls a checkpoint's network out in
closed loop (:func:`elmp.policy.rollout.rollout`), with the clearance projection and homing by
default (``--planner policy``) or without them (``--planner network``, the paper's protocol)."""

from __future__ import annotations

import time

import numpy as np

from elmp.errors import InputError
from elmp.planning.base import REACTIVE, Planner, as_problems, check_workers, no_trajectory, problem_indices, task_seed
from elmp.policy.config import ClearanceConfig, HomingConfig
from elmp.protocol import DT, MAX_STEPS, ORIENTATION_TOLERANCE_DEG, POSITION_TOLERANCE_M
from elmp.types import Problem, Trajectory


def policy_statics(builder, p: Problem, seed: int):
    """The problem's observation statics from its own seed (so batching does not change them) ->
    (Statics or None, the reason it cannot be rolled out, or None): a start that collides (mesh
    checker) is ``start_invalid``; a goal-configuration network whose target has no
    collision-free IK solution is ``unreachable_target``. Neither stops a batch."""
    from elmp.verification.collision import check_configurations

    env, slf, _ = check_configurations(p, np.asarray(p.start, dtype=np.float64)[None])
    if env[0] or slf[0]:
        return None, "start_invalid"
    try:
        return builder.statics(p, np.random.default_rng(seed)), None
    except InputError as e:
        if e.field != "target":
            raise
        return None, "unreachable_target"


# --------------------------------------------------------------------------- learned policies
#: the learned planners' clearance projection unless told otherwise (elmp.policy.clearance)
DEFAULT_CLEARANCE = ClearanceConfig()


#: and their final approach to the goal configuration (elmp.policy.config.HomingConfig)
DEFAULT_HOMING = HomingConfig()


class PolicyPlanner(Planner):
    """A learned policy (any checkpoint kind: elmp, mpinets, bbox) rolled out in closed loop.

    Parameters
    ----------
    checkpoint : str or dict
        A checkpoint file (``elmp.checkpoint/1``) or its loaded dict.
    batch_size : int
        1 (default): one problem at a time, honest per-problem times. More: batched rollouts.
    max_steps : int
        Step cap (150, MπNets).
    pos_tol, rot_tol_deg : float
        Stop once within these of the target (1 cm, 15°).
    device : str
        Torch device of the policy.
    threads : int, optional
        Torch intra-op threads while planning (restored afterwards); None leaves torch's setting.
    warmup : bool
        Roll the first problem out for a couple of steps before timing anything, so the first
        timed query does not pay for one-off allocations.
    dt : float
        Time step of the rollout's waypoints (0.08 s, the protocol's).
    name : str, optional
        Default ``"{network kind}-{stage}"`` from the checkpoint, e.g. ``"elmp-apg"``, with
        ``"+clearance"`` when the projection is on.
    clearance : ClearanceConfig or None
        After each step, project the configuration away from the observed scene cloud
        (:mod:`elmp.policy.clearance`; default: its default settings); None or 0 iterations: the
        network alone.
    homing : HomingConfig or None
        Near the target, step straight to the goal configuration (default: its default settings;
        goal-configuration networks); None or radius 0: the network to the end.
    compile : bool
        Run the step's network and FK as compiled kernels (:func:`elmp.policy.networks.compile_policy`):
        several times faster per step once built; building costs seconds in each process.
    """

    kind = REACTIVE

    def __init__(
        self,
        checkpoint,
        batch_size: int = 1,
        max_steps: int = MAX_STEPS,
        pos_tol: float = POSITION_TOLERANCE_M,
        rot_tol_deg: float = ORIENTATION_TOLERANCE_DEG,
        device: str = "cpu",
        threads: int | None = None,
        warmup: bool = True,
        dt: float = DT,
        name: str | None = None,
        clearance=DEFAULT_CLEARANCE,
        homing=DEFAULT_HOMING,
        compile: bool = False,
    ):
        from elmp.policy.checkpoint import check_robot, load_checkpoint, load_policy

        for key, v in (("batch_size", batch_size), ("max_steps", max_steps)):
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
                raise InputError(f"expected an integer >= 1, got {v!r}", key)
        if threads is not None:
            check_workers(threads)
        self.path = checkpoint if isinstance(checkpoint, str) else None
        ck = load_checkpoint(checkpoint, map_location=device) if isinstance(checkpoint, str) else checkpoint
        if isinstance(ck, dict):
            check_robot(ck)
        try:
            policy = load_policy(ck, device=device)
            self.net, self.builder = policy.net, policy.builder
        except (KeyError, TypeError, RuntimeError) as e:
            raise InputError(f"cannot restore a policy from it ({type(e).__name__}: {e})", "checkpoint") from e
        if compile:  # the policy step's no-gradient path in compiled kernels (elmp.policy.networks)
            from elmp.policy.networks import compile_policy

            compile_policy(self.net, self.builder)
        net_kind = ck.get("network", {}).get("kind", "elmp")
        if clearance is not None and not isinstance(clearance, ClearanceConfig):
            raise InputError(f"expected a ClearanceConfig or None, got {type(clearance).__name__}", "clearance")
        self.clearance = clearance if clearance is not None and clearance.active else None
        if homing is not None and not isinstance(homing, HomingConfig):
            raise InputError(f"expected a HomingConfig or None, got {type(homing).__name__}", "homing")
        if homing is not None and homing.active and not self.builder.goal_q and homing is not DEFAULT_HOMING:
            import logging

            logging.getLogger("elmp.evaluation").warning(
                "homing needs a goal-configuration network; %s has none, so its rollouts do not home", net_kind
            )
        self.homing = homing if homing is not None and homing.active and self.builder.goal_q else None
        self.name = name or f"{net_kind}-{ck.get('stage', 'policy')}" + ("+clearance" if self.clearance else "") + (
            "+homing" if self.homing else "")  # fmt: skip
        self.info = {
            "checkpoint": self.path,
            "stage": ck.get("stage"),
            "step": ck.get("step"),
            "preset": ck.get("preset"),
            "network_kind": net_kind,
            "compiled": bool(compile),
        }
        self.batch_size, self.max_steps = int(batch_size), int(max_steps)
        self.pos_tol, self.rot_tol_deg, self.dt = float(pos_tol), float(rot_tol_deg), float(dt)
        self.device, self.threads, self.warmup = device, threads, bool(warmup)
        self._warm = False

    def config(self) -> dict:
        return {
            **self.info,
            "name": self.name,
            "batch_size": self.batch_size,
            "max_steps": self.max_steps,
            "pos_tol": self.pos_tol,
            "rot_tol_deg": self.rot_tol_deg,
            "device": self.device,
            "threads": self.threads,
            "dt": self.dt,
            "clearance": None if self.clearance is None else self.clearance.to_dict(),
            "homing": None if self.homing is None else self.homing.to_dict(),
        }

    def _statics(self, p: Problem, seed: int):
        return policy_statics(self.builder, p, seed)

    def plan_many(self, problems, seed=0, workers=None, progress=None, indices=None) -> list[Trajectory]:
        from elmp.policy.observation import stack_statics
        from elmp.policy.rollout import rollout
        from elmp.runtime import torch_threads

        problems = as_problems(problems)
        idx = problem_indices(indices, len(problems))
        seeds = [task_seed(seed, i) for i in idx]
        out: list[Trajectory] = []
        with torch_threads(self.threads):
            if self.warmup and not self._warm and problems:
                rollout(self.net, self.builder, problems[:1], max_steps=2, seed=0)
                self._warm = True
            for b0 in range(0, len(problems), self.batch_size):
                batch, bseeds = problems[b0 : b0 + self.batch_size], seeds[b0 : b0 + self.batch_size]
                t0 = time.perf_counter()
                prepared = [self._statics(p, s) for p, s in zip(batch, bseeds)]
                live = [k for k, (st, _) in enumerate(prepared) if st is not None]
                t_st = time.perf_counter() - t0
                r = None
                if live:
                    statics = stack_statics([prepared[k][0] for k in live], device=self.builder.model.device)
                    r = rollout(self.net, self.builder, [batch[k] for k in live], self.max_steps, self.pos_tol,
                                self.rot_tol_deg, statics=statics, clearance=self.clearance,
                                clearance_seeds=[bseeds[k] for k in live], homing=self.homing)  # fmt: skip
                solution = t_st + (r.total_time_s if r else 0.0)
                cold = t_st + (r.first_action_time_s if r else 0.0)
                for k, p in enumerate(batch):
                    info = {"batch_size": len(batch), "seed": bseeds[k], "index": idx[b0 + k]}
                    if k not in live:
                        out.append(no_trajectory(p, self.name, prepared[k][1], solution, **info))
                        continue
                    i = live.index(k)
                    q = np.asarray(r.configurations[i], dtype=np.float64)
                    reached = bool(r.reached[i])
                    out.append(
                        Trajectory(
                            problem_id=p.id, configurations=q, dt=self.dt, planner=self.name,
                            planning_time_s=solution, first_action_time_s=cold,
                            extras={
                                "success": reached, "reason": "ok" if reached else "step_cap",
                                "has_trajectory": True, "steps": len(q) - 1,
                                "position_error": float(r.position_error[i]),
                                "rotation_error_deg": float(r.rotation_error_deg[i]), **info,
                            },
                        )
                    )  # fmt: skip
                if progress is not None:
                    progress(len(out))
        return out
