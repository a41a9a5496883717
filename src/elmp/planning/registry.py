"""The planner registry: every planner name, how to build it, which options it takes and
whether it is learned. The CLI, the evaluation, the API and the demo find planners here only;
adding a planner is one :class:`PlannerEntry`.

It sits above :mod:`elmp.planning` (the planner classes) and
:mod:`elmp.planning.hybrid` (which builds on them), so neither imports the other's users.
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Callable

from elmp.errors import InputError
from elmp.planning.base import Planner
from elmp.planning.classical import OMPL_NAMES, BaselinePlanner, OMPLPlanner
from elmp.planning.policy import PolicyPlanner


@dataclasses.dataclass(frozen=True)
class PlannerEntry:
    """One planner name: how to build it, which options it takes, whether it is learned (takes
    a checkpoint), and one line of help (the CLI's ``--planner`` help is made from these)."""

    name: str
    factory: Callable[..., Planner]
    options: tuple[str, ...]
    learned: bool
    help: str


def _hybrid(checkpoint=None, **kw) -> Planner:
    from elmp.planning.hybrid import HybridPlanner

    return HybridPlanner(checkpoint, **kw)


def _policy(checkpoint=None, **kw) -> Planner:
    if checkpoint is None:
        from elmp.checkpoints import default_checkpoint

        checkpoint = default_checkpoint()
    return PolicyPlanner(checkpoint, **kw)


def _network(checkpoint=None, **kw) -> Planner:
    """The network alone (the paper's protocol): ``policy`` without the clearance projection and
    without homing; the metrics record it as planner ``network``."""
    from elmp.policy.config import ClearanceConfig, HomingConfig

    kw.setdefault("name", "network")
    return _policy(checkpoint, clearance=ClearanceConfig(iterations=0), homing=HomingConfig(radius=0.0), **kw)


REGISTRY: dict[str, PlannerEntry] = {
    e.name: e
    for e in (
        PlannerEntry("hybrid", _hybrid, ("cfg", "workers", "threads", "time_limit", "device", "name", "clearance",
                                          "homing", "compile"),
                     True, "the policy proposes, verification judges, RRTConnect finishes (selection, refinement: "
                     "options)"),
        PlannerEntry("policy", _policy, ("batch_size", "max_steps", "device", "threads", "warmup", "name", "clearance",
                                          "homing", "compile"),
                     True,
                     "the learned policy in closed loop: each network step followed by the clearance projection, "
                     "homing near the goal"),
        PlannerEntry("network", _network, ("batch_size", "max_steps", "device", "threads", "warmup", "name",
                                            "compile"), True,
                     "the network alone, nothing after its steps (the paper's protocol)"),
        *(PlannerEntry(n, lambda n=n, **kw: OMPLPlanner(n, **kw), ("time_limit", "workers"), False,
                       f"OMPL {n} in worker processes") for n in OMPL_NAMES),
        PlannerEntry("optimizer", lambda **kw: BaselinePlanner("optimizer", **kw), ("cfg", "workers", "time_limit"),
                     False, "batched trajectory optimisation"),
        PlannerEntry("mpc", lambda **kw: BaselinePlanner("mpc", **kw), ("cfg", "workers"), False,
                     "one-step-lookahead MPC"),
    )
}  # fmt: skip
PLANNER_NAMES = tuple(REGISTRY)
DEFAULT_PLANNER = "hybrid"


def get_planner(name: str | None = None, checkpoint=None, **options) -> Planner:
    """The planner called ``name`` (default ``hybrid``) from :data:`REGISTRY`.

    Parameters
    ----------
    name : str, optional
        One of :data:`PLANNER_NAMES`, or a checkpoint path (a ``.pt`` name or an existing file),
        which means ``policy`` with that checkpoint. None: ``policy`` when a checkpoint is given,
        else ``hybrid``.
    checkpoint : str or dict, optional
        The model of a learned planner (``hybrid``, ``policy``); default the one shipped in
        :mod:`elmp.checkpoints`.
    **options
        The planner's options (:attr:`PlannerEntry.options`); options that are None are ignored.

    Raises
    ------
    InputError
        Unknown name (field ``planner``), a checkpoint for a classical planner, a missing or
        unreadable checkpoint (field ``checkpoint``), an option the planner does not take (named).
    """
    if name is not None and name not in REGISTRY:
        if name.endswith(".pt") or os.path.isfile(name):
            if checkpoint is not None:
                raise InputError("give a planner name or a checkpoint, not both", "planner")
            checkpoint, name = name, "policy"
        else:
            raise InputError(
                f"unknown planner {name!r}; known: {', '.join(PLANNER_NAMES)}, or a checkpoint file", "planner"
            )
    if name is None:
        name = "policy" if checkpoint is not None else DEFAULT_PLANNER
    entry = REGISTRY[name]
    if checkpoint is not None and not entry.learned:
        raise InputError(f"{name} is a classical planner: it takes no checkpoint", "planner")
    opts = {k: v for k, v in options.items() if v is not None}
    unknown = sorted(set(opts) - set(entry.options))
    if unknown:
        raise InputError(f"option(s) {unknown} do not apply to {name}", unknown[0])
    return entry.factory(checkpoint=checkpoint, **opts) if entry.learned else entry.factory(**opts)


__all__ = ["DEFAULT_PLANNER", "PLANNER_NAMES", "REGISTRY", "PlannerEntry", "get_planner"]
