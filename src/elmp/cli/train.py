"""Learning: behaviour cloning, APG fine-tuning, the transfer study, shipping a model."""

from __future__ import annotations

import os
import time

from elmp.cli.common import seed_arg
from elmp.errors import InputError

TRAIN_PRESETS = ("cpu", "paper")


#: the train-bc flags: every BCConfig field named here is a flag with the field's type and default
BC_FLAGS = {
    "data": "expert HDF5 from generate-data",
    "out": "checkpoint path (.pt); <stem>.best.pt and <stem>.logs/ beside it",
    "preset": "network and observation sizes",
    "kind": "network: elmp (the paper's PointNet++), mpinets, bbox, or local (scene encoded once per problem, FK "
            "keypoints per step; trains by trajectory)",
    "epochs": "passes over the data",
    "max_steps": "stop after this many steps (overrides --epochs)",
    "batch_size": "per process (kind local: trajectories); default: the preset's",
    "traj_steps": "kind local: waypoints per trajectory and step (default: all)",
    "lr": "learning rate", "lr_decay": "factor per --lr-decay-steps", "lr_decay_steps": "steps per --lr-decay",
    "grad_clip": "gradient-norm clip", "lambda_action": "weight of the action term",
    "lambda_fk": "weight of the FK sphere-centre term",
    "amp": "mixed precision: auto is bf16 on CUDA, off on CPU",
    "seed": "initialisation and batch order", "data_seed": "seed of the observation point samples",
    "val_every": "steps between validations", "val_n": "held-out validation problems (0: none)",
    "val_steps": "rollout steps of a validation problem",
    "val_problems": "a problem file for validation instead of sampled problems",
    "checkpoint_every": "steps between checkpoints", "log_dir": "CSV / TensorBoard logs (default: <stem>.logs)",
    "device": "torch device", "threads": "torch threads",
    "init": "start from this checkpoint's weights (and its network's sizes, unless --network changes them)",
    "data_limit": "use only the trajectories of the data file's first N tasks (data-size ablations)",
    "goal_q": "condition the network on the goal configuration as well (the problem's, or the nearest collision-free "
              "IK solution of the target pose); not in the paper",
    "exact_clearance": "kind local: each keypoint also sees its nearest raw scene point (--init from a network "
                       "without it widens that network: same actions at step 0)",
    "network": "KEY=VALUE sizes over the preset's network (decoder=1024,512,512 kp_hidden=128 n_tokens=512 ...)",
    "labels": "teacher-labels files (teacher-student rounds; several: aggregated) whose states each step adds",
    "labels_batch": "labelled states per step", "label_weight": "weight of the teacher-label term",
    "label_focus": "the labelled states where the teacher stepped in (projection, homing) weigh 1 + this",
    "label_clearance": "weight of a one-sided clearance term at the labelled states: a sphere of the network's step "
                       "nearer the scene than the label's (up to --label-clearance-margin) costs the square of the "
                       "difference, in m (0: off)",
    "label_clearance_margin": "m: the clearance term looks only at spheres the label holds nearer than this",
    "expert_weight": "weight of the expert term (0: the labels only)",
    "train_only": "train only the parameters whose names start with one of these (push. exact_proj.: a new head "
                  "on a network held as --init gave it); default: every parameter",
}  # fmt: skip


#: the finetune flags (APGConfig; --env, the loss weights and the switches are added beside them)
APG_FLAGS = {
    "problems": "or a problem file to draw from", "out": "the fine-tuned checkpoint (.pt)",
    "problems_fraction": "with --problems: the share of each batch from the file (the rest sampled from --env)",
    "horizon": "rollout steps per problem", "batch_size": "problems per iteration and process (default: the "
    "preset's)", "max_steps": "iterations (one batch of problems each)",
    "lr": "learning rate", "lr_decay": "factor per --lr-decay-steps", "lr_decay_steps": "iterations per --lr-decay",
    "grad_clip": "gradient-norm clip", "preset": "sets the default batch size",
    "seed": "problem seed (>= 20000: never an evaluation seed)", "tool": "random, none, or a tool name",
    "hard_fraction": "share of hard problems sampled", "amp": "mixed precision: auto is bf16 on CUDA, off on CPU",
    "clearance": "roll out and validate with the planners' clearance projection after each step (elmp.policy."
                 "clearance, default settings; its correction is not differentiated)",
    "teacher": "teacher-student: the clearance projection labels every state the network alone visits (see "
               "--w-teacher); validation judges the network alone",
    "val_every": "iterations between validations", "val_n": "validation problems (0: none)",
    "val_steps": "rollout steps of a validation problem", "val_problems": "a problem file for validation",
    "checkpoint_every": "iterations between checkpoints", "log_dir": "CSV / TensorBoard logs (default: <stem>.logs)",
    "device": "torch device", "threads": "torch threads",
}  # fmt: skip


APG_WEIGHT_FLAGS = {
    "w_target": "weight of the target term", "lambda_rot": "rotation share of the target term",
    "w_col": "weight of the collision hinges", "epsilon": "collision hinge margin (m)",
    "w_smooth": "weight of the smoothness term", "lambda_vel": "velocity share of the smoothness term",
    "lambda_acc": "acceleration share of the smoothness term",
    "w_cartesian": "> 0: APG-Cartesian (TCP path length term)",
    "w_teacher": "> 0 (with --teacher): weight of the teacher term, the squared correction the clearance projection "
                 "makes to the network's step at the state the network reached",
    "self_margins": "per-pair self-collision margins (pairs that are structurally near keep their own)",
    "target_form": "target term: squared errors (paper) or distances (a gradient that keeps its size near the "
                   "target)",
}  # fmt: skip


#: the transfer flags (TransferConfig)
TRANSFER_FLAGS = {
    "checkpoint": "the pre-trained checkpoint", "env": "the unseen family (cabinet, bin)", "out": "output folder",
    "budgets": "numbers of problems", "batch_size": "APG problems per iteration",
    "horizon": "APG rollout steps per problem", "apg_lr": "APG learning rate",
    "apg_w_target": "APG target-loss weight", "apg_target_form": "APG target loss form",
    "apg_passes": "APG passes over each budget's problems (1: one run through them, snapshotted at each budget)",
    "bc_lr": "BC learning rate", "bc_epochs": "BC passes over each budget's trajectories",
    "bc_batch_size": "BC transitions per step (a network trained on whole trajectories: its preset's trajectories)",
    "planner": "expert planner of the BC arm",
    "planner_time_limit": "expert planner budget per problem (s)", "expert_workers": "expert planning processes",
    "eval_problems": "held-out problem file (default: sampled at the benchmark set's seed)",
    "n_eval": "held-out problems", "eval_steps": "rollout step cap of the evaluation",
    "eval_batch_size": "problems rolled out together in the evaluation",
    "planners": "how each model is evaluated: the network alone, --planner policy, or both",
    "threads": "torch threads",
}  # fmt: skip
#: transfer flags older than their fields keep their names
TRANSFER_NAMES = {"apg_w_target": "w-target", "apg_target_form": "target-form", "planner_time_limit": "time-limit",
                  "expert_workers": "workers"}  # fmt: skip


def cmd_train_bc(args) -> int:
    from elmp.cli.flags import config_kwargs
    from elmp.policy.checkpoint import invocation
    from elmp.training.bc import train_bc
    from elmp.training.config import BCConfig

    cfg = BCConfig(**config_kwargs(BCConfig, args, names=BC_FLAGS), progress=not args.quiet, resume=not args.restart,
                   command=invocation())  # fmt: skip
    t0 = time.perf_counter()
    ck = train_bc(cfg)
    if int(os.environ.get("RANK", "0")) == 0:
        m = ck.get("metrics", {})
        val = f", validation success {m['val_success']:.1%}" if "val_success" in m else ""
        print(f"trained {cfg.kind} ({cfg.preset}) to step {ck['step']} ({ck['epoch']:.2f} epochs) in "
              f"{time.perf_counter() - t0:.0f} s{val}; checkpoint {cfg.out}")  # fmt: skip
    return 0


def cmd_finetune(args) -> int:
    from elmp.cli.flags import config_kwargs
    from elmp.policy.checkpoint import invocation
    from elmp.training.apg import train_apg
    from elmp.training.config import APGConfig, APGLossWeights

    if not args.env and not args.problems:
        raise InputError("give --env FAMILY... or --problems FILE", "env")
    w = APGLossWeights(**config_kwargs(APGLossWeights, args, names=APG_WEIGHT_FLAGS))
    cfg = APGConfig(**config_kwargs(APGConfig, args, names=APG_FLAGS), envs=tuple(args.env or ()), weights=w,
                    checkpoint_steps=args.activation_checkpointing, progress=not args.quiet,
                    resume=not args.restart, command=invocation())  # fmt: skip
    t0 = time.perf_counter()
    ck = train_apg(cfg, args.checkpoint)
    if int(os.environ.get("RANK", "0")) == 0:
        m = ck.get("metrics", {})
        val = f", validation success {m['val_success']:.1%}" if "val_success" in m else ""
        print(f"APG fine-tuned to step {ck['step']} in {time.perf_counter() - t0:.0f} s{val}; checkpoint {cfg.out}")
    return 0


def cmd_transfer(args) -> int:
    from elmp.cli.flags import config_kwargs
    from elmp.policy.checkpoint import invocation
    from elmp.training.transfer import TransferConfig, run_transfer

    kw = config_kwargs(TransferConfig, args, flags=TRANSFER_NAMES, names=TRANSFER_FLAGS)
    cfg = TransferConfig(**kw, progress=not args.quiet, command=invocation())
    curve = run_transfer(cfg)
    print(f"{'model':<10} {'planner':<8} {'success':>8} {'env col':>8} {'pos<1cm':>8} {'median pos cm':>14} "
          f"{'APG vs BC: success p':>21}")  # fmt: skip
    for pl in curve["planners"]:
        rows = [("pre", curve["pre"][pl])] + [(f"{a}-{n}", r) for a in ("apg", "bc") for n, r in curve[a][pl].items()]
        for name, r in rows:
            med = r.get("position_error_m_median")
            pair = curve["paired"][pl].get(name[4:]) if name.startswith("apg-") else None
            p = "" if pair is None else f"{pair['success']['p_value']:.3g}"
            print(f"{name:<10} {pl:<8} {r['success_rate']:>8.1%} {r['env_collision_rate']:>8.1%} "
                  f"{r['position_within_1cm']:>8.1%} {'-' if med is None else f'{100 * med:.1f}':>14} "
                  f"{p:>21}")  # fmt: skip
    print(f"wrote {os.path.join(cfg.out, 'curve.json')} and curve.png")
    return 0


def cmd_ship(args) -> int:
    from elmp.checkpoints import describe, shipped_path
    from elmp.policy.checkpoint import ship_checkpoint

    if not os.path.exists(args.checkpoint):
        raise InputError(f"{args.checkpoint}: no such file", "--checkpoint")
    out = args.out or shipped_path()
    ship_checkpoint(args.checkpoint, out, note=args.note)
    print(describe(out))
    return 0


def register(sub) -> None:
    """Add this group's verbs to the subparsers ``sub``."""
    from elmp.cli.flags import add_config_flags
    from elmp.policy.config import KINDS
    from elmp.training.config import AMP_MODES, TARGET_FORMS, APGConfig, APGLossWeights, BCConfig
    from elmp.training.transfer import EVAL_PLANNERS, TransferConfig

    s = sub.add_parser(
        "train-bc",
        help="behaviour-cloning pre-training",
        description="Train a policy network on expert trajectories (BC loss: action + FK-sphere term). Rerun the "
        "same command to resume from OUT; under torchrun it trains data-parallel.",
    )
    add_config_flags(s, BCConfig, BC_FLAGS, {"preset": TRAIN_PRESETS, "kind": KINDS, "amp": AMP_MODES})
    s.add_argument("--restart", action="store_true", help="ignore an existing OUT instead of resuming it")
    s.add_argument("--quiet", action="store_true")
    s.set_defaults(func=cmd_train_bc, outputs=("out",))

    s = sub.add_parser(
        "finetune",
        help="APG fine-tuning on sampled problems (no expert data)",
        description="Fine-tune a checkpoint with Analytical Policy Gradients: unroll the policy through the "
        "differentiable kinematics on freshly sampled problems and backpropagate target, collision and smoothness "
        "losses. Rerun the same command to resume from OUT; under torchrun it trains data-parallel.",
    )
    s.add_argument("--checkpoint", required=True, help="the policy to start from (BC or APG checkpoint)")
    s.add_argument("--env", nargs="+", help="scene families to sample problems from")
    add_config_flags(s, APGConfig, APG_FLAGS, {"preset": TRAIN_PRESETS, "amp": AMP_MODES})
    add_config_flags(s, APGLossWeights, APG_WEIGHT_FLAGS, {"target_form": TARGET_FORMS})
    ck = s.add_mutually_exclusive_group()
    ck.add_argument(
        "--no-activation-checkpointing",
        dest="activation_checkpointing",
        action="store_false",
        help="keep every step's activations (faster; with a PointNet++ kind several GB more memory)",
    )
    ck.add_argument(
        "--activation-checkpointing",
        dest="activation_checkpointing",
        action="store_true",
        help="recompute each step's activations in the backward pass (less memory, slower)",
    )
    s.set_defaults(activation_checkpointing=None)  # the network's own choice (local: off, PointNet++: on)
    s.add_argument("--restart", action="store_true", help="ignore an existing OUT instead of resuming it")
    s.add_argument("--quiet", action="store_true")
    s.set_defaults(func=cmd_finetune, outputs=("out",))

    s = sub.add_parser(
        "transfer",
        help="APG vs BC fine-tuning on an unseen family against the number of problems",
        description="From a checkpoint pre-trained on other families: APG fine-tuning on sampled problems of ENV, "
        "snapshotted after each budget of problems, beside BC fine-tuning on expert trajectories of the same "
        "problems; every model evaluated on held-out ENV problems with the network alone and with --planner policy "
        "(continuous verifier), APG against BC paired. Writes OUT/curve.json and curve.png. Rerun the same "
        "command to resume.",
    )
    choices = {"apg_target_form": TARGET_FORMS, "planners": EVAL_PLANNERS}
    add_config_flags(s, TransferConfig, TRANSFER_FLAGS, choices, flags=TRANSFER_NAMES)
    s.add_argument("--seed", type=seed_arg, default=0, help="unused: every stage has its own fixed seeds")
    s.add_argument("--quiet", action="store_true", help="no progress bars")
    s.set_defaults(func=cmd_transfer)

    s = sub.add_parser(
        "ship",
        help="make a checkpoint the package's default model",
        description="Write an inference-only copy of a trained checkpoint (optimizer state dropped, training "
        "commands kept) as the package's default model (src/elmp/checkpoints/elmp-cpu.pt) or --out, and describe it.",
    )
    s.add_argument("--checkpoint", required=True, help="a trained checkpoint (stage bc or apg)")
    s.add_argument("--out", help="where to write (default: the package's default model)")
    s.add_argument("--note", help="a line recorded in the checkpoint's provenance")
    s.add_argument("--seed", type=seed_arg, default=0, help="unused; accepted for uniformity")
    s.set_defaults(func=cmd_ship, outputs=("out",))
