"""What a policy network is, without torch: its kinds and its sizes (:class:`NetworkConfig`), and
the settings of the clearance projection that follows its steps (:class:`ClearanceConfig`, used
by :mod:`elmp.policy.clearance`).
The command line's parser, the presets and the checkpoint format read these; the modules that
build the networks (:mod:`elmp.policy.networks`, :mod:`elmp.policy.local`) import them."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import asdict, dataclass

from elmp.errors import InputError

#: the normal push (``LocalOptions.push_normal``) reads a keypoint's exact clearance in these units
#: (m), capped at this many: in metres it is a few per cent of its first layer's input, too faint to
#: place a kink at the projection's margin (5 cm) within the steps an Adam learning rate allows
CLEARANCE_UNIT, CLEARANCE_CAP = 0.02, 5.0


@dataclass(frozen=True)
class SAConfig:
    n_centres: int
    radius: float
    k: int
    channels: tuple[int, ...]


@dataclass(frozen=True)
class PointNetOptions:
    """The PointNet++ kinds' own sizes (``elmp``, ``mpinets``, ``bbox``: :mod:`elmp.policy.networks`):
    two set-abstraction levels and the global one."""

    sa1: SAConfig = SAConfig(512, 0.05, 128, (64, 64, 64))
    sa2: SAConfig = SAConfig(128, 0.3, 128, (128, 128, 256))
    sa3: tuple[int, ...] = (512, 512, 1024)


@dataclass(frozen=True)
class LocalOptions:
    """The ``local`` kind's own sizes (:mod:`elmp.policy.local`): scene tokens once per problem, FK
    keypoints per step."""

    n_tokens: int = 256  # scene tokens: the first n_tokens scene points (FPS order) as centres
    token_radius: float = 0.08
    token_k: int = 16
    token_channels: tuple[int, ...] = (32, 64)
    neighbours: int = 4  # tokens each keypoint gathers
    kp_hidden: int = 64
    kp_out: int = 16
    n_tool_keypoints: int = 16
    exact_clearance: bool = False  # also the nearest raw scene point of each keypoint
    jacobian_head: bool = False  # also a push per keypoint, mapped to joints through the Jacobian transpose
    push_hidden: int = 0  # the head's push: 0 a linear map of the keypoint's feature, else an MLP this wide
    push_scale: float = 1.0  # the push's output is multiplied by this (an Adam step on it moves the arm less)
    push_normal: bool = False  # the MLP push also scales each keypoint's outward normal (needs exact_clearance)
    # a second push at the configuration the step proposes: FK there, each keypoint's exact clearance
    # and outward normal there, a learned length along it (needs jacobian_head and exact_clearance)
    lookahead: bool = False
    lookahead_target: bool = False  # the look-ahead's length also reads the TCP's distance to the target at q'
    # the look-ahead applied this many times, each at the configuration the last one proposed (the
    # same weights: a sweep of the step's landing point, not a wider network)
    lookahead_steps: int = 1

    def __post_init__(self):
        if self.push_normal and not (self.jacobian_head and int(self.push_hidden) > 0 and self.exact_clearance):
            raise InputError("push_normal=true needs jacobian_head=true, push_hidden > 0 and exact_clearance=true",
                             "network")  # fmt: skip
        if self.lookahead and not (self.jacobian_head and self.exact_clearance):
            raise InputError("lookahead=true needs jacobian_head=true and exact_clearance=true", "network")
        if self.lookahead_target and not self.lookahead:
            raise InputError("lookahead_target=true needs lookahead=true", "network")
        if not 1 <= int(self.lookahead_steps) <= 8:
            raise InputError(f"lookahead_steps must be 1 to 8, got {self.lookahead_steps}", "network")
        if int(self.lookahead_steps) > 1 and not self.lookahead:
            raise InputError("lookahead_steps > 1 needs lookahead=true", "network")


def _options_from_dict(cls, d: dict):
    """``cls`` (an options dataclass) from its dict: lists back to tuples, nested SAConfigs rebuilt;
    keys that are not its fields are ignored (a flat network dict of an older checkpoint holds every
    kind's fields)."""
    import typing

    hints = typing.get_type_hints(cls)
    kw = {}
    for f in dataclasses.fields(cls):
        if f.name not in d:
            continue
        v = d[f.name]
        if hints[f.name] is SAConfig and isinstance(v, dict):
            v = SAConfig(int(v["n_centres"]), float(v["radius"]), int(v["k"]), tuple(v["channels"]))
        elif isinstance(v, list):
            v = tuple(v)
        kw[f.name] = v
    return cls(**kw)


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
    options: type | None = None  # the kind's own sizes, a frozen dataclass (NetworkConfig.options); None: none


#: every network kind: a new kind is its module (with its options dataclass, if it has sizes of its own)
#: plus one line here (the built-in kinds keep theirs above, so that this module needs no torch)
NETWORK_KINDS = {
    k.name: k
    for k in (
        # the paper's PointNet++ with the target pose; MπNets'; the tool as a box
        NetworkKind("elmp", "elmp.policy.networks", "PolicyNet", options=PointNetOptions),
        NetworkKind("mpinets", "elmp.policy.networks", "PolicyNet", options=PointNetOptions),
        NetworkKind("bbox", "elmp.policy.networks", "PolicyNet", tool_points=False, options=PointNetOptions),
        # scene tokens once per problem, FK keypoints per step
        NetworkKind("local", "elmp.policy.local", "LocalPolicyNet", context=True, options=LocalOptions),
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
class NetworkConfig:
    """Sizes of one policy network (see the presets in :mod:`elmp.policy.presets`): what every kind
    has (the encoders of q, the target pose and the tool, the decoder, the joint count, the goal
    configuration input) and ``options``, the kind's own sizes (an instance of its registry entry's
    ``options`` class; None: that class's defaults)."""

    kind: str = "elmp"
    q_encoder: tuple[int, ...] = (32, 64, 128, 128, 64)
    pose_encoder: tuple[int, ...] = (64, 64)
    tool_encoder: tuple[int, ...] = (32, 64)
    decoder: tuple[int, ...] = (4096, 2048, 2048)
    dof: int = 7
    goal_q: bool = False  # condition on the goal configuration too (see the module docstring)
    options: object = None

    def __post_init__(self):
        entry = NETWORK_KINDS.get(self.kind) if isinstance(self.kind, str) else None
        if entry is None or entry.options is None:  # (an unknown kind is refused where a network is built)
            return
        if self.options is None:
            object.__setattr__(self, "options", entry.options())
        elif not isinstance(self.options, entry.options):
            raise InputError(f"kind {self.kind!r} takes {entry.options.__name__}, got "
                             f"{type(self.options).__name__}", "network.options")  # fmt: skip

    def with_options(self, **changes) -> NetworkConfig:
        """This configuration with some of its kind's options changed."""
        return dataclasses.replace(self, options=dataclasses.replace(self.options, **changes))

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> NetworkConfig:
        """From :meth:`to_dict`'s form, or the flat form of older checkpoints (every kind's fields
        side by side: the kind's own are taken, the others dropped)."""
        d = dict(d)
        kind = d.get("kind", "elmp")
        entry = NETWORK_KINDS.get(kind) if isinstance(kind, str) else None
        opts = d.pop("options", None)
        common = {f.name for f in dataclasses.fields(cls)}
        flat = {k: d.pop(k) for k in list(d) if k not in common}
        if entry is not None and entry.options is not None:
            opts = _options_from_dict(entry.options, opts if isinstance(opts, dict) else flat)
        for k in ("q_encoder", "pose_encoder", "tool_encoder", "decoder"):
            if k in d:
                d[k] = tuple(d[k])
        return cls(**d, options=opts)


def override_network(cfg: NetworkConfig, items) -> NetworkConfig:
    """``cfg`` with sizes changed by ``KEY=VALUE`` strings (``elmp train-bc --network``): a field
    every kind has (``decoder=1024,512,512``) or one of the kind's own options (``n_tokens=512``,
    ``kp_hidden=128``); a tuple field takes comma-separated integers. InputError naming ``network``
    for an unknown key or a value of the wrong kind."""
    common = {f.name: f for f in dataclasses.fields(cfg) if f.name not in ("kind", "options", "goal_q", "dof")}
    own = {f.name: f for f in dataclasses.fields(cfg.options)} if cfg.options is not None else {}
    top, opts = {}, {}
    for item in items or ():
        key, sep, text = str(item).partition("=")
        key = key.strip()
        if not sep or not text.strip():
            raise InputError(f"expected KEY=VALUE, got {item!r}", "network")
        if key in common:
            old, dest = getattr(cfg, key), top
        elif key in own:
            old, dest = getattr(cfg.options, key), opts
        else:
            raise InputError(f"unknown size {key!r}; known: {sorted(common) + sorted(own)}", "network")
        try:
            if isinstance(old, tuple):
                v = tuple(int(x) for x in text.split(","))
                ok = all(x > 0 for x in v)
            elif isinstance(old, bool):
                v = {"true": True, "false": False}[text.strip().lower()]
                ok = True
            elif isinstance(old, int):
                v = int(text)
                ok = v > 0
            else:
                v = float(text)
                ok = math.isfinite(v) and v > 0
        except (ValueError, KeyError):
            ok = False
        if ok and key == "decoder" and any(x >= 16 and x % 16 for x in v):  # (GroupNorm in 16 groups)
            raise InputError(f"decoder widths of 16 or more must be multiples of 16, got {text!r}", "network")
        if not ok:
            kind = type(old).__name__
            want = "positive integers, comma-separated" if isinstance(old, tuple) else f"a positive {kind}"
            raise InputError(f"{key}: expected {want} like {old!r}, got {text!r}", "network")
        dest[key] = v
    out = dataclasses.replace(cfg, **top)
    return out.with_options(**opts) if opts else out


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
    problems under that check: ``reports/verification/README.md``; the iterations and the taper on
    the selection sets: ``reports/learning/README.md``);
    ``taper`` (m, 0: off): while the TCP is within this distance of the target position the
    margin of every sphere shrinks linearly to 0 (a target may lie closer to an obstacle than
    ``margin``: near it the projection only resolves penetration); ``cloud_points``: the size of
    the cloud it keeps clear of, sampled from each problem's scene like the network's observation
    but denser (a point-cloud scene: that many of its points) — the network's own 4,096 leave gaps of
    several centimetres on large surfaces; 0: the network's observation cloud."""

    margin: float = 0.05
    iterations: int = 6
    step: float = 2.0
    taper: float = 0.10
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
