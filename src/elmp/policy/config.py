"""What a policy network is, without torch: its kinds and its sizes (:class:`NetworkConfig`), and
the settings of the clearance projection that follows its steps (:class:`ClearanceConfig`, used
by :mod:`elmp.policy.clearance`).
The command line's parser, the presets and the checkpoint format read these; the modules that
build the networks (:mod:`elmp.policy.networks`, :mod:`elmp.policy.local`) import them."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

from elmp.errors import InputError


@dataclass(frozen=True)
class NetworkKind:
    """A kind of policy network, as the rest of the house needs to know it.

    ``module`` / ``cls``: where its network lives (imported when one is built; the class has
    ``build(cfg, builder)``). ``context``: it encodes the scene once per problem and steps only
    what q moves (``context`` / ``step``; BC feeds it whole trajectories, DDP cannot hook it);
    otherwise each step reads the whole observation cloud through ``forward``. ``tool_points``:
    its observation samples the held tool's surface (else the tool reaches it as a box)."""

    name: str
    module: str
    cls: str
    context: bool = False
    tool_points: bool = True


#: every network kind: a new kind is its module plus one line here
NETWORK_KINDS = {
    k.name: k
    for k in (
        NetworkKind("elmp", "elmp.policy.networks", "PolicyNet"),  # the paper's PointNet++ with the target pose
        NetworkKind("mpinets", "elmp.policy.networks", "PolicyNet"),  # MπNets' PointNet++
        NetworkKind("bbox", "elmp.policy.networks", "PolicyNet", tool_points=False),  # the tool as a box
        NetworkKind("local", "elmp.policy.local", "LocalPolicyNet", context=True),  # scene tokens, FK keypoints
    )
}
KINDS = tuple(NETWORK_KINDS)
POINTNET_KINDS = tuple(k for k, v in NETWORK_KINDS.items() if v.cls == "PolicyNet")


def network_kind(name: str) -> NetworkKind:
    """The registry entry of network kind ``name``; InputError naming the field otherwise."""
    try:
        return NETWORK_KINDS[name]
    except (KeyError, TypeError):
        raise InputError(f"unknown network kind {name!r}; known: {list(KINDS)}", "kind") from None


@dataclass(frozen=True)
class SAConfig:
    n_centres: int
    radius: float
    k: int
    channels: tuple[int, ...]


@dataclass(frozen=True)
class NetworkConfig:
    """Sizes of one policy network (see the presets in :mod:`elmp.policy.presets`)."""

    kind: str = "elmp"
    sa1: SAConfig = SAConfig(512, 0.05, 128, (64, 64, 64))
    sa2: SAConfig = SAConfig(128, 0.3, 128, (128, 128, 256))
    sa3: tuple[int, ...] = (512, 512, 1024)
    q_encoder: tuple[int, ...] = (32, 64, 128, 128, 64)
    pose_encoder: tuple[int, ...] = (64, 64)
    tool_encoder: tuple[int, ...] = (32, 64)
    decoder: tuple[int, ...] = (4096, 2048, 2048)
    dof: int = 7
    goal_q: bool = False  # condition on the goal configuration too (see the module docstring)
    # kind "local" only (elmp.policy.local): scene tokens once per problem, FK keypoints per step
    n_tokens: int = 256  # scene tokens: the first n_tokens scene points (FPS order) as centres
    token_radius: float = 0.08
    token_k: int = 16
    token_channels: tuple[int, ...] = (32, 64)
    neighbours: int = 4  # tokens each keypoint gathers
    kp_hidden: int = 64
    kp_out: int = 16
    n_tool_keypoints: int = 16
    exact_clearance: bool = False  # also the nearest raw scene point of each keypoint (elmp.policy.local)

    def to_dict(self) -> dict:
        from dataclasses import asdict

        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> NetworkConfig:
        d = dict(d)
        for k in ("sa1", "sa2"):
            if isinstance(d.get(k), dict):
                s = dict(d[k])
                d[k] = SAConfig(int(s["n_centres"]), float(s["radius"]), int(s["k"]), tuple(s["channels"]))
        for k in ("sa3", "q_encoder", "pose_encoder", "tool_encoder", "decoder", "token_channels"):
            if k in d:
                d[k] = tuple(d[k])
        return cls(**d)


def _check_non_negative(cfg, prefix: str, numbers=(), integers=()) -> None:
    """InputError naming ``prefix.field`` unless each of ``numbers`` is a finite number >= 0 and
    each of ``integers`` an integer >= 0."""
    for key in numbers:
        v = getattr(cfg, key)
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
            raise InputError(f"must be a finite number >= 0, got {v!r}", f"{prefix}.{key}")
    for key in integers:
        v = getattr(cfg, key)
        if isinstance(v, bool) or not isinstance(v, int) or v < 0:
            raise InputError(f"must be an integer >= 0, got {v!r}", f"{prefix}.{key}")


@dataclass(frozen=True)
class ClearanceConfig:
    """``margin`` (m): the clearance each sphere should keep from the cloud; ``iterations``: gradient
    steps per policy step (0 turns the projection off); ``step``: their size (rad per m² of
    ``E``'s gradient); ``max_correction`` (rad, 0: unbounded): the largest change of a joint in
    one iteration, so one policy step's correction is at most ``iterations × max_correction`` —
    unbounded, the projection jumps the arm up to a radian between waypoints, through obstacles
    that only a continuous check of the swept path sees (the default was chosen on selection
    problems under that check: ``reports/verification/README.md``);
    ``taper`` (m, 0: off): while the TCP is within this distance of the target position the
    margin of every sphere shrinks linearly to 0 (a target may lie closer to an obstacle than
    ``margin``: near it the projection only resolves penetration); ``cloud_points``: the size of
    the cloud it keeps clear of, sampled from each problem's scene like the network's observation
    but denser (a point-cloud scene: that many of its points) — the network's own 4,096 leave gaps of
    several centimetres on large surfaces; 0: the network's observation cloud."""

    margin: float = 0.05
    iterations: int = 3
    step: float = 2.0
    taper: float = 0.25
    cloud_points: int = 16384
    max_correction: float = 0.02

    def __post_init__(self):
        _check_non_negative(
            self, "clearance", ("margin", "step", "taper", "max_correction"), ("iterations", "cloud_points")
        )

    @property
    def active(self) -> bool:
        return self.iterations > 0 and self.step > 0

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass(frozen=True)
class HomingConfig:
    """The rollout's final approach: within ``radius`` (m) of the target position the rollout stops
    asking the network and steps straight towards the goal configuration in joint space, at most
    ``max_step`` rad per joint per step (the network's own steps are ~0.05), the clearance
    projection still after each step. The network hovers 1–2 cm short of many targets; the goal
    configuration is an input it already has (goal-configuration networks only; others never
    home). ``radius`` 0: never."""

    radius: float = 0.03
    max_step: float = 0.05

    def __post_init__(self):
        _check_non_negative(self, "homing", ("radius", "max_step"))

    @property
    def active(self) -> bool:
        return self.radius > 0 and self.max_step > 0

    def to_dict(self) -> dict:
        return asdict(self)
