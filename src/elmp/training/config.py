"""The configurations of the training stages, declared once: BC (:class:`BCConfig`), APG
(:class:`APGConfig` with its :class:`APGLossWeights`). Their fields' types and defaults are the
``train-bc`` / ``finetune`` flags' (:mod:`elmp.cli.flags`); this module imports no torch, so the
command line's parser stays fast to build."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from elmp.errors import InputError
from elmp.problems.seeds import APG_BASE

AMP_MODES = ("auto", "none", "bf16", "fp16")


def check_amp(mode: str) -> None:
    if mode not in AMP_MODES:
        raise InputError(f"amp {mode!r}; known: {', '.join(AMP_MODES)}", "amp")


@dataclass
class BCConfig:
    data: str
    out: str
    preset: str = "cpu"
    kind: str = "elmp"  # elmp | mpinets | bbox | local
    epochs: float = 1.0
    max_steps: int | None = None  # overrides epochs
    batch_size: int | None = None  # per rank; None: the preset's
    # trajectory batches (kind "local" only): each step takes batch_size whole trajectories, encodes
    # each problem once, and steps traj_steps of its waypoints (None: all of them)
    traj_steps: int | None = None
    lr: float = 1e-4
    lr_decay: float = 0.5  # lr = lr0 · lr_decay^(step / lr_decay_steps)
    lr_decay_steps: int = 20_000
    grad_clip: float = 1.0
    lambda_action: float = 1.0
    lambda_fk: float = 1.0
    amp: str = "auto"  # auto (bf16 on CUDA, off on CPU) | none | bf16 | fp16
    seed: int = 0  # init, batch order
    data_seed: int = 0  # observation constants (scene / tool point samples)
    val_every: int = 1000
    val_n: int = 32
    val_seed: int = 8000
    val_envs: tuple[str, ...] = ("tabletop", "cubby", "dresser")
    val_steps: int = 100
    val_problems: str | None = None  # a problem file instead of sampled ones
    checkpoint_every: int = 500
    log_dir: str | None = None  # default: <out stem>.logs
    device: str = "cpu"
    threads: int | None = None
    progress: bool = True
    resume: bool = True
    init: str | None = None  # start from another checkpoint's weights
    data_limit: int | None = None  # only the trajectories of the data file's first N tasks
    goal_q: bool = False  # condition the network on the goal configuration (NetworkConfig.goal_q)
    exact_clearance: bool = False  # kind local: nearest raw scene point per keypoint (NetworkConfig)
    network: tuple[str, ...] = ()  # KEY=VALUE sizes over the preset's (elmp.policy.config.override_network)
    #: teacher-student rounds (elmp.training.distill): labels files of ``teacher-labels``, aggregated;
    #: each step adds ``labels_batch`` of their states, the network's step regressed onto the label
    labels: tuple[str, ...] = ()
    labels_batch: int = 512
    label_weight: float = 1.0
    label_focus: float = 0.0  # the corrective labelled states (the teacher stepped in) weigh 1 + this
    #: weight of the one-sided clearance term: the network's step may not bring a sphere nearer the
    #: scene than the teacher's label does, up to ``label_clearance_margin`` (m) (0: off)
    label_clearance: float = 0.0
    label_clearance_margin: float = 0.05
    expert_weight: float = 1.0  # 0: the labels only (the expert file still gives the data's scale)
    #: train only the parameters whose names start with one of these (``push.``: a Jacobian head on a
    #: network held as --init gave it); empty: every parameter
    train_only: tuple[str, ...] = ()
    command: str | None = None  # the CLI command line, recorded in the checkpoint

    def __post_init__(self):
        from elmp.policy.config import network_kind

        kind = network_kind(self.kind)
        check_amp(self.amp)
        for name in ("lr", "epochs", "grad_clip"):
            if not (getattr(self, name) > 0 and math.isfinite(getattr(self, name))):
                raise InputError(f"{name} must be a positive number, got {getattr(self, name)!r}", name)
        if self.exact_clearance and not kind.context:
            raise InputError(f"exact_clearance is a feature of the local network, not of {self.kind!r}",
                             "exact_clearance")  # fmt: skip
        if self.traj_steps is not None and int(self.traj_steps) < 1:
            raise InputError(f"must be >= 1 (waypoints per trajectory), got {self.traj_steps!r}", "traj_steps")
        if self.data_limit is not None and int(self.data_limit) < 1:
            raise InputError(f"must be >= 1 (a number of tasks), got {self.data_limit!r}", "data_limit")
        self.val_envs = tuple(self.val_envs)
        self.labels = tuple(self.labels or ())
        self.network = tuple(self.network or ())
        self.train_only = tuple(self.train_only or ())
        if self.labels and not kind.context:
            raise InputError(f"teacher labels train a network that encodes its scene once (--kind local), not "
                             f"{self.kind!r}", "labels")  # fmt: skip
        if int(self.labels_batch) < 1:
            raise InputError(f"must be >= 1 (states per step), got {self.labels_batch!r}", "labels_batch")
        for name in ("label_weight", "expert_weight", "label_focus", "label_clearance", "label_clearance_margin"):
            v = getattr(self, name)
            if not (v >= 0 and math.isfinite(v)):
                raise InputError(f"{name} must be a non-negative number, got {v!r}", name)
        if self.expert_weight == 0 and not self.labels:
            raise InputError("expert_weight 0 leaves nothing to learn from: give --labels", "expert_weight")


#: problem seeds APG samples from: far from the expert data (100…), validation (8000…) and the
#: held-out benchmark sets (9000…), so fine-tuning never sees an evaluation problem
APG_SEED_BASE = APG_BASE


TARGET_FORMS = ("squared", "distance")


@dataclass
class APGLossWeights:
    # the hinges sum over H steps x (M + S) spheres; a unit target weight lets them drown the
    # target term (a policy then learns to stay clear and stop short), hence 10
    w_target: float = 10.0
    lambda_rot: float = 0.1
    w_col: float = 1.0
    epsilon: float = 0.03
    w_smooth: float = 1.0
    lambda_vel: float = 1.0
    lambda_acc: float = 1.0
    w_cartesian: float = 0.0  # > 0: APG-Cartesian
    #: > 0: teacher-student — the network's step is pulled toward what the clearance projection
    #: makes of it at the same state (elmp.training.apg.teacher_step), on the states the network
    #: itself visits
    w_teacher: float = 0.0
    self_margins: bool = True  # per-pair self-collision margins (self_margins), not one ε for all
    target_form: str = "squared"  # or "distance" (see target_loss)

    def __post_init__(self):
        if self.target_form not in TARGET_FORMS:
            raise InputError(f"unknown target loss form {self.target_form!r}; use squared or distance", "target_form")


@dataclass
class APGConfig:
    out: str
    envs: tuple[str, ...] = ("tabletop", "cubby", "dresser")
    problems: str | None = None  # a problem file to draw from instead of sampling
    problems_fraction: float = 1.0  # with problems: the share of each batch from the file, the rest sampled
    horizon: int = 69
    batch_size: int | None = None  # per rank; None: the preset's
    max_steps: int = 1000
    lr: float = 1e-4
    lr_decay: float = 0.5
    lr_decay_steps: int = 5000
    grad_clip: float = 1.0
    weights: APGLossWeights = field(default_factory=APGLossWeights)
    preset: str = "cpu"
    seed: int = APG_SEED_BASE
    tool: str = "random"
    hard_fraction: float = 0.0
    amp: str = "auto"
    checkpoint_steps: bool | None = None  # activation checkpointing per step; None: the network's own choice
    clearance: bool = False  # roll out (and validate) with the default clearance projection, straight-through
    #: the teacher of ``weights.w_teacher``: the default clearance projection (its margin, clouds);
    #: the rollout follows the network alone (validation too) unless ``clearance`` is also set
    teacher: bool = False
    val_every: int = 100
    val_n: int = 32
    val_seed: int = 8000
    val_envs: tuple[str, ...] | None = None  # default: envs
    val_steps: int = 100
    val_problems: str | None = None
    checkpoint_every: int = 25
    log_dir: str | None = None
    device: str = "cpu"
    threads: int | None = None
    progress: bool = True
    resume: bool = True
    command: str | None = None  # the CLI command line, recorded in the checkpoint

    def __post_init__(self):
        from elmp.problems.sampling import check_env

        check_amp(self.amp)
        if isinstance(self.weights, dict):
            self.weights = APGLossWeights(**self.weights)
        self.envs = tuple(self.envs)
        if not (0.0 < self.problems_fraction <= 1.0):
            raise InputError(f"must be in (0, 1], got {self.problems_fraction!r}", "problems_fraction")
        if self.problems_fraction < 1.0 and not self.problems:
            raise InputError("a share of problems from a file needs --problems FILE", "problems_fraction")
        if not self.problems or self.problems_fraction < 1.0:
            if not self.envs:
                raise InputError("give --env (one or more scene families) or --problems FILE", "envs")
            for e in self.envs:
                check_env(e)
        if self.seed < APG_SEED_BASE:
            raise InputError(f"APG problem seeds start at {APG_SEED_BASE} (below are expert/validation/benchmark "
                             f"seeds); got {self.seed}", "seed")  # fmt: skip
        for name in ("lr", "grad_clip"):
            v = getattr(self, name)
            if not (v > 0 and math.isfinite(v)):
                raise InputError(f"{name} must be a positive number, got {v!r}", name)
        if self.weights.w_teacher > 0 and not self.teacher:
            raise InputError("w_teacher needs the teacher (--teacher)", "w_teacher")
        if self.teacher and not self.weights.w_teacher > 0:
            raise InputError("--teacher needs a positive --w-teacher", "w_teacher")
        if self.horizon < 1 or self.max_steps < 0:
            raise InputError("horizon must be >= 1 and max_steps >= 0", "horizon")
