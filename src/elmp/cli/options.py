"""Flag groups several verbs share: the planner and its options, the clearance projection and
homing, point-cloud scenes, velocity scaling."""

from __future__ import annotations

import os

from elmp.cli.common import seed_arg
from elmp.errors import InputError


def add_scale_options(s) -> None:
    s.add_argument(
        "--velocity-scale",
        type=float,
        help="time the path at this share of the velocity limits, (0, 1] "
        "(default: the problem's own velocity_scale, else 1)",
    )
    s.add_argument("--acceleration-scale", type=float, help="the same for the acceleration and jerk limits")


def add_cloud_options(s) -> None:
    g = s.add_argument_group("point-cloud scene")
    g.add_argument("--scene-cloud", metavar="CLOUD", help="replace every problem's scene with this point cloud "
                   "(.npy N x 3, .ply, .pcd; metres, robot base frame, without the robot itself)")  # fmt: skip
    g.add_argument("--point-radius", type=float, metavar="M", help="radius (m) of each cloud point's ball, the margin "
                   "for the gaps between points (default: the median spacing, 2 mm - 5 cm)")  # fmt: skip


def with_scene_cloud(args, problems):
    """The problems with their scenes replaced by --scene-cloud (unchanged without it)."""
    if getattr(args, "scene_cloud", None) is None:
        if getattr(args, "point_radius", None) is not None:
            raise InputError("--point-radius needs --scene-cloud", "--point-radius")
        return problems
    import dataclasses

    from elmp.geometry.cloud import PointCloud, load_cloud
    from elmp.types import Scene

    path = os.path.abspath(args.scene_cloud)
    try:
        cloud = PointCloud(load_cloud(path), args.point_radius, path=path)
    except InputError as e:
        if e.field == "point_cloud.point_radius":
            raise InputError(e.message, "--point-radius") from None
        raise
    return [dataclasses.replace(p, scene=Scene((), dict(p.scene.extras), cloud)) for p in problems]


#: CLI flag -> planner option (the registry says which planner takes which)
PLANNER_FLAGS = {"--workers": "workers", "--time-limit": "time_limit", "--batch-size": "batch_size",
                  "--max-steps": "max_steps", "--threads": "threads", "--compile": "compile"}  # fmt: skip


def planner_from_args(args):
    """The planner of ``plan`` / ``evaluate`` from --planner / --checkpoint and their options
    (:data:`elmp.planning.registry.REGISTRY` says which planner takes which option)."""
    from elmp.planning.registry import DEFAULT_PLANNER, PLANNER_NAMES, REGISTRY, get_planner

    name = args.planner or DEFAULT_PLANNER
    if name not in REGISTRY:
        raise InputError(f"unknown planner {name!r}; known: {', '.join(PLANNER_NAMES)}", "--planner")
    entry = REGISTRY[name]
    for flag, v in (("--workers", args.workers), ("--batch-size", args.batch_size), ("--max-steps", args.max_steps)):
        if v is not None and v < 1:
            raise InputError(f"must be >= 1, got {v}", flag)
    if args.time_limit is not None and not args.time_limit > 0:
        raise InputError(f"must be positive, got {args.time_limit}", "--time-limit")
    opts = {}
    for flag, key in PLANNER_FLAGS.items():
        v = getattr(args, key)
        if v is None:
            continue
        if key not in entry.options:
            raise InputError(f"{name} takes no {flag}", flag)
        opts[key] = v
    if "device" in entry.options:
        opts["device"] = args.device
    from elmp.cli.flags import config_from_flags, flag_of, given
    from elmp.policy.config import ClearanceConfig, HomingConfig

    for key, cls, prefix, names in (("clearance", ClearanceConfig, "clearance-", None),
                                    ("homing", HomingConfig, "", HOMING_NAMES)):  # fmt: skip
        value = config_from_flags(cls, args, prefix, names)
        if value is None:
            continue
        if key not in entry.options:
            flag = flag_of(next(iter(given(cls, args, prefix, names))), prefix, names)
            raise InputError(f"{name} takes no {flag} (it is the learned planners')", flag)
        opts[key] = value
    if args.checkpoint:
        if not entry.learned:
            raise InputError(f"{name} is a classical planner: it takes no checkpoint (learned: hybrid, policy)",
                             "--checkpoint")  # fmt: skip
        if not os.path.exists(args.checkpoint):
            raise InputError(f"{args.checkpoint}: no such file", "--checkpoint")
    return get_planner(name, checkpoint=args.checkpoint or None, **opts)


#: the clearance projection's flags (ClearanceConfig): ``--clearance-<field>``
CLEARANCE_HELP = {
    "iterations": "gradient steps per policy step of the clearance projection away from the observed scene cloud "
                  "(0: the network alone)",
    "margin": "clearance the projection keeps from the cloud, m",
    "step": "projection step size",
    "taper": "within this distance of the target (m) the margin shrinks to 0 (0: never)",
    "cloud_points": "points of each scene the projection keeps clear of (0: the network's observation cloud)",
    "max_correction": "the largest change of a joint per projection iteration, rad (0: unbounded)",
}  # fmt: skip
#: homing's flags (HomingConfig): --homing-radius, --homing-step
HOMING_HELP = {
    "radius": "within this distance of the target (m) step straight to the goal configuration instead of asking "
              "the network (0: never)",
    "max_step": "the largest such step per joint, rad",
}  # fmt: skip
HOMING_NAMES = {"radius": "homing-radius", "max_step": "homing-step"}


def add_clearance_options(g, who: str) -> None:
    """The --clearance-* flags (unset: the planner's own default), each help led by ``who``."""
    from elmp.cli.flags import add_config_flags
    from elmp.policy.config import ClearanceConfig

    add_config_flags(g, ClearanceConfig, {k: who + v for k, v in CLEARANCE_HELP.items()}, prefix="clearance-",
                     unset=True)  # fmt: skip


def add_homing_options(g, who: str) -> None:
    """The --homing-* flags (unset: the planner's own default), each help led by ``who``."""
    from elmp.cli.flags import add_config_flags
    from elmp.policy.config import HomingConfig

    add_config_flags(g, HomingConfig, {k: who + v for k, v in HOMING_HELP.items()}, flags=HOMING_NAMES, unset=True)


def clearance_from_args(args):
    """The ClearanceConfig the --clearance-* flags ask for (defaults for those not given), or None
    when no such flag is given (the planner's own default)."""
    from elmp.cli.flags import config_from_flags
    from elmp.policy.config import ClearanceConfig

    return config_from_flags(ClearanceConfig, args, prefix="clearance-")


def homing_from_args(args):
    """The HomingConfig the --homing-* flags ask for (defaults for those not given), or None."""
    from elmp.cli.flags import config_from_flags
    from elmp.policy.config import HomingConfig

    return config_from_flags(HomingConfig, args, flags=HOMING_NAMES)


def add_planner_options(s) -> None:
    from elmp.planning.registry import DEFAULT_PLANNER, REGISTRY

    g = s.add_argument_group("planner")
    names = "; ".join(f"{e.name}: {e.help}" for e in REGISTRY.values())
    g.add_argument("--planner", help=f"default {DEFAULT_PLANNER}. {names}")
    g.add_argument("--checkpoint", help="the model of the learned planners (hybrid, policy); default: the model "
                   "shipped with elmp")  # fmt: skip
    g.add_argument("--time-limit", type=float, help="budget per problem (s): hybrid (default 20, all stages), OMPL "
                   "planners (default 5) and the optimizer (default 20)")  # fmt: skip
    g.add_argument("--workers", type=int, help="worker processes of the classical planners (default 1, so per-problem "
                   "times are not shared)")  # fmt: skip
    g.add_argument("--batch-size", type=int, help="policies: problems rolled out together (default 1: honest "
                   "per-problem times; more: throughput, each problem reports its batch's times)")  # fmt: skip
    g.add_argument("--max-steps", type=int, help="policies: rollout step cap (default 150)")
    g.add_argument("--device", default="cpu", help="policies: torch device")
    g.add_argument("--threads", type=int, help="policies: torch threads while planning")
    g.add_argument(
        "--compile",
        action="store_const",
        const=True,
        default=None,
        help="policies, hybrid: run the policy step's network and FK as torch.compile kernels (seconds to "
        "build in each process; for a GPU: on the CPU the default numpy step is as fast)",
    )
    add_clearance_options(g, "policy, hybrid: ")
    add_homing_options(g, "policy, hybrid: ")
    s.add_argument("--seed", type=seed_arg, default=0, help="run seed; problem i is planned with a seed from (seed, i)")
    s.add_argument("--quiet", action="store_true", help="no progress bar")
