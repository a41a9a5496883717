"""Classical baselines, judged by the same mesh checker as the learned planners.

- ``optimizer``: batched trajectory optimisation from analytic-IK goals (cuRobo-trajopt-like),
  :func:`elmp.evaluation.baselines.optimizer.plan`;
- ``mpc``: a local reactive MPC on joint increments (cuRobo-MPC-like),
  :func:`elmp.evaluation.baselines.mpc.plan`.

Both are ``plan(problem, cfg=..., seed=0) -> Trajectory`` and never raise on a failed plan:
``trajectory.extras["success"]`` and ``extras["reason"]`` report it (bad input raises
:class:`elmp.errors.InputError`).
"""

from elmp.evaluation.baselines import mpc, optimizer

PLANNERS = {"optimizer": optimizer.plan, "mpc": mpc.plan}

__all__ = ["PLANNERS", "mpc", "optimizer"]
