"""Every planner behind one interface, and only planners.

- :mod:`elmp.planning.base`: the :class:`~elmp.planning.base.Planner` interface (``plan_many``:
  problems -> one trajectory each), seeds, the result of a run without a path;
- :mod:`elmp.planning.registry`: planner names -> planners (:func:`get_planner`);
- :mod:`elmp.planning.policy`: the learned policy in closed loop (``policy``, ``network``);
- :mod:`elmp.planning.hybrid`: the default — the policy proposes, verification judges,
  RRTConnect finishes (optionally selection among more rollouts and the optimizer's refinement);
- :mod:`elmp.planning.classical`: OMPL (:mod:`elmp.planning.ompl`) and the optimiser / MPC
  baselines (:mod:`elmp.planning.optimizer`, :mod:`elmp.planning.mpc`) under the interface;
  :mod:`elmp.planning.approach` for goals and starts near contact;
- :mod:`elmp.planning.workers`: the spawn worker pools that keep OMPL out of this process;
- :mod:`elmp.planning.postprocess`: shortcutting and resampling of classical paths.

Planning imports verification (:mod:`elmp.verification`), the policy and the robot, never
evaluation, training or the viewer.
"""

from elmp.planning.base import Planner
from elmp.planning.registry import DEFAULT_PLANNER, PLANNER_NAMES, get_planner

__all__ = ["DEFAULT_PLANNER", "PLANNER_NAMES", "Planner", "get_planner"]
