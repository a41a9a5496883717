"""Checkpoints: weights + full configuration + normalisation + code version, one file, atomic.

The format belongs to the policy (training writes it, planning, evaluation, deployment and the
shipped model read it, none of them importing ``elmp.training``). :class:`Checkpoint` is the
typed record; on disk it is a plain dict (:meth:`Checkpoint.to_dict`) saved with ``torch.save``
and read with ``weights_only=True`` (no pickled code runs on load):

- ``format`` "elmp.checkpoint/1", ``stage`` ("init" | "bc" | "apg"), ``step``, ``epoch``;
- ``robot``: the robot's name (:func:`elmp.robot.description.get_robot`); checkpoints written
  before it was recorded are the Panda's;
- ``network`` (NetworkConfig as a dict), ``preset`` (name), ``observation`` (point counts),
  ``tool_points`` (observation mode), ``config`` (the stage's config as a dict);
- ``normalisation``: joint ``lower`` / ``upper`` (q → [−1, 1], the limits the network was
  trained with: loading normalises with them, whatever the robot description says today) and
  ``action_scale``;
- ``model`` (state_dict), ``optimizer``, ``rng`` (torch CPU RNG state), ``metrics``;
- ``code_version``: package version and, when run from a git checkout, the commit;
- ``config["command"]``: the command line that trained it, when it came from the CLI (an APG
  checkpoint keeps its parent's stage, step and config, command included, under ``init``).

:func:`ship_checkpoint` makes the inference-only copy that ships in the package
(:mod:`elmp.checkpoints`): optimizer and RNG state dropped, the lineage of training commands kept.
"""

from __future__ import annotations

import os
import shlex
import subprocess
import sys
import time
from dataclasses import dataclass, field, fields
from functools import lru_cache
from typing import TYPE_CHECKING

import numpy as np

from elmp.errors import InputError

if TYPE_CHECKING:  # (annotations only: check_robot and the bundle path need no torch)
    import torch

FORMAT = "elmp.checkpoint/1"
STAGES = ("init", "bc", "apg")


@dataclass
class Checkpoint:
    """One checkpoint, typed. ``network`` / ``observation`` are kept as the dicts of
    :class:`elmp.policy.networks.NetworkConfig` / :class:`elmp.policy.presets.ObservationPreset`
    (what is on disk); :meth:`from_dict` validates them by building the configs."""

    stage: str
    network: dict
    observation: dict
    normalisation: dict  # lower, upper (dof,), action_scale (dof,)
    model: dict  # state_dict
    robot: str = "panda"
    preset: str = "cpu"
    tool_points: bool = True
    step: int = 0
    epoch: float | None = None
    config: dict = field(default_factory=dict)
    metrics: dict = field(default_factory=dict)
    optimizer: dict | None = None
    rng: torch.Tensor | None = None
    data: dict | None = None
    init: dict | None = None
    code_version: dict | None = None
    provenance: dict | None = None

    def to_dict(self) -> dict:
        d = {f.name: getattr(self, f.name) for f in fields(self)}
        return {"format": FORMAT, **{k: v for k, v in d.items() if v is not None}}

    @classmethod
    def from_dict(cls, d: dict, where: str = "checkpoint") -> Checkpoint:
        """Validate a loaded dict: its format, stage, network and observation configs, and the
        normalisation's length against the network's joints. Errors name ``where``."""
        from elmp.policy.config import NetworkConfig
        from elmp.policy.presets import ObservationPreset

        if not isinstance(d, dict) or d.get("format") != FORMAT:
            fmt = d.get("format") if isinstance(d, dict) else type(d).__name__
            raise InputError(f"not an elmp checkpoint (format {fmt!r})", where)
        known = {f.name for f in fields(cls)}
        kw = {k: v for k, v in d.items() if k in known}
        for k in ("stage", "network", "observation", "normalisation", "model"):
            if k not in kw:
                raise InputError(f"the checkpoint has no {k!r}", where)
        if kw["stage"] not in STAGES:
            raise InputError(f"unknown stage {kw['stage']!r}; known: {STAGES}", f"{where}.stage")
        try:
            net = NetworkConfig.from_dict(kw["network"])
            ObservationPreset(**kw["observation"])
        except (TypeError, ValueError, KeyError) as e:
            raise InputError(f"unreadable network or observation config ({e})", where) from e
        norm = kw["normalisation"]
        for k in ("lower", "upper"):
            if len(norm.get(k, ())) != net.dof:
                raise InputError(f"expected {net.dof} joint limits, got {norm.get(k)!r}", f"{where}.normalisation.{k}")
        return cls(**kw)

    def network_config(self):
        from elmp.policy.config import NetworkConfig

        return NetworkConfig.from_dict(self.network)

    def policy(self, device="cpu", dtype=None):
        """-> :class:`elmp.policy.networks.Policy` (network in eval mode) on the recorded robot,
        normalising q with the recorded joint limits (``dtype`` default float32)."""
        import torch

        from elmp.policy.networks import Policy, build_network
        from elmp.policy.observation import ObservationBuilder
        from elmp.policy.presets import ObservationPreset
        from elmp.robot.description import get_robot
        from elmp.robot.model import RobotModel

        dtype = dtype or torch.float32
        model = RobotModel(get_robot(self.robot), dtype=dtype, device=device)
        cfg = self.network_config()
        limits = (np.asarray(self.normalisation["lower"]), np.asarray(self.normalisation["upper"]))
        try:
            builder = ObservationBuilder(model, ObservationPreset(**self.observation), tool_points=self.tool_points,
                                         goal_q=cfg.goal_q, limits=limits)  # fmt: skip
            net = build_network(cfg, builder).to(device=device, dtype=dtype)
            net.load_state_dict(self.model)
        except (ValueError, RuntimeError, KeyError, TypeError, IndexError) as e:  # sizes or weights that do not fit
            msg = (str(e).splitlines() or [type(e).__name__])[0][:200]
            raise InputError(f"the checkpoint's network cannot be built from it ({type(e).__name__}: {msg})",
                             "checkpoint") from None  # fmt: skip
        net.eval()
        return Policy(net, builder)


@lru_cache(maxsize=1)
def code_version() -> dict:
    from importlib.metadata import PackageNotFoundError, version

    try:
        v = version("elmp")
    except PackageNotFoundError:  # pragma: no cover - running from a plain source tree
        v = "unknown"
    out = {"package": v, "commit": None, "dirty": None}
    here = os.path.dirname(os.path.abspath(__file__))
    try:
        out["commit"] = subprocess.run(
            ["git", "rev-parse", "HEAD"], cwd=here, capture_output=True, text=True, timeout=5, check=True
        ).stdout.strip()
        status = subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=no"], cwd=here, capture_output=True, text=True,
            timeout=5, check=True,
        ).stdout  # fmt: skip
        out["dirty"] = bool(status.strip())
    except (OSError, subprocess.SubprocessError):
        pass
    return out


def invocation() -> str:
    """The current process's command line as a shell string (``elmp train-bc …``), recorded in
    checkpoints so that a shipped model names the command that made it."""
    prog = os.path.basename(sys.argv[0]) if sys.argv and sys.argv[0] else "python"
    if prog in ("__main__.py", "cli.py"):
        prog = "elmp"
    return shlex.join([prog, *sys.argv[1:]])


def init_record(ck: dict) -> dict:
    """What a run records of the checkpoint it started from (its ``init``; :func:`lineage` walks
    these): that checkpoint's stage, step, training config, data and its own ``init``."""
    return {k: ck.get(k) for k in ("stage", "step", "config", "data", "init")}


def lineage(ck: dict) -> list[dict]:
    """The training stages behind a checkpoint, oldest first: ``[{"stage", "step", "command",
    "data"}, …]`` (BC, then APG …), from its ``init`` chain."""
    chain, node = [], ck
    while isinstance(node, dict) and node.get("stage"):
        cfg = node.get("config") or {}
        chain.append({"stage": node.get("stage"), "step": node.get("step"), "command": cfg.get("command"),
                      "data": node.get("data")})  # fmt: skip
        node = node.get("init")
    return chain[::-1]


def ship_checkpoint(src: str | dict, dst: str, note: str | None = None, max_mb: float = 30.0) -> dict:
    """Write the inference-only copy of ``src`` to ``dst`` (atomic): weights, network and
    observation config, normalisation, training config, metrics and code version; optimizer and
    RNG state dropped. Adds ``provenance``: the source file, when it was shipped, the training
    lineage (:func:`lineage`) and ``note``. Refuses a result larger than ``max_mb`` MB."""
    ck = load_checkpoint(src) if isinstance(src, str) else dict(src)
    if ck.get("stage") not in ("bc", "apg"):
        stage = ck.get("stage")
        raise InputError(f"only trained checkpoints ship (stage bc or apg), got stage {stage!r}", "checkpoint")
    keep = ("stage", "step", "epoch", "network", "preset", "observation", "tool_points", "config",
            "normalisation", "model", "metrics", "init", "data", "code_version", "robot")  # fmt: skip
    out = {k: ck[k] for k in keep if k in ck}
    out["provenance"] = {
        "source": os.path.abspath(src) if isinstance(src, str) else None,
        "shipped_at": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "lineage": lineage(ck),
        "note": note,
    }
    save_checkpoint(dst, out)
    mb = os.path.getsize(dst) / 2**20
    if mb > max_mb:
        os.unlink(dst)
        raise InputError(f"the shipped checkpoint would be {mb:.1f} MB, over the {max_mb:g} MB limit", "checkpoint")
    from elmp.policy.bundle import beside_path, numpy_policy_of

    # its numpy bundle beside it (elmp.policy.bundle): planning with it needs no torch
    saved = load_checkpoint(dst)
    if numpy_policy_of(load_policy(saved), dst, saved, beside_path(dst)) is None and os.path.exists(beside_path(dst)):
        os.unlink(beside_path(dst))  # (an older network's bundle: never used for this file, but misleading)
    return out


def save_checkpoint(path: str, payload: dict) -> None:
    """Write atomically: a reader (or a kill) never sees a half-written file."""
    payload = dict(payload, format=FORMAT)
    payload.setdefault("code_version", code_version())
    d = os.path.dirname(os.path.abspath(path))
    os.makedirs(d, exist_ok=True)
    import torch

    from elmp.files import atomic_write

    atomic_write(path, lambda f: torch.save(payload, f), binary=True)  # fsynced, then renamed


def load_checkpoint(path: str, map_location="cpu") -> dict:
    import torch

    if not os.path.exists(path):
        raise InputError(f"checkpoint {path} does not exist", "checkpoint")
    try:
        ck = torch.load(path, map_location=map_location, weights_only=True)
    except Exception as e:  # a truncated or foreign file: one line, not a pickle traceback
        text = str(e)
        if "weights_only" in text or "Unsupported global" in text or "Unpickl" in type(e).__name__:
            why = "it holds Python objects beyond tensors and plain data; refused, since loading it could run code"
        else:
            why = (text.splitlines()[0] if text else type(e).__name__)[:160]
        raise InputError(f"{path} is not a readable elmp checkpoint: {why}", "checkpoint") from None
    fmt = ck.get("format") if isinstance(ck, dict) else None
    if fmt != FORMAT:
        raise InputError(f"{path} is not an elmp checkpoint (format {fmt!r})", "checkpoint")
    return ck


def load_policy(source, device="cpu", dtype=None):
    """The one way from a checkpoint to a :class:`elmp.policy.networks.Policy` (network in eval
    mode, with its observation builder): ``source`` is a checkpoint path, a loaded checkpoint
    dict, a Policy (returned as it is) or a ``(net, builder)`` pair."""
    from elmp.policy.networks import Policy

    if isinstance(source, Policy):
        return source
    if isinstance(source, tuple) and len(source) == 2:
        return Policy(source[0], source[1])
    if isinstance(source, (str, os.PathLike)):
        source = load_checkpoint(os.fspath(source), map_location=device)
    if not isinstance(source, dict):
        raise InputError(f"expected a checkpoint path or dict, a Policy or (net, builder), got {type(source).__name__}",
                         "checkpoint")  # fmt: skip
    return Checkpoint.from_dict(source).policy(device, dtype)


def check_robot(ck: dict, where: str = "checkpoint") -> None:
    """Refuse a policy of another robot than the default one (the robot being planned for)."""
    from elmp.robot.description import robot_ref

    theirs, ours = ck.get("robot", "panda"), robot_ref()
    if theirs != ours:
        raise InputError(f"the checkpoint is a policy of robot {theirs!r}; these problems are for robot {ours!r} "
                         f"(give a checkpoint trained for it, or a classical planner: --planner rrtconnect)",
                         where)  # fmt: skip


def fresh_checkpoint(network, observation, preset: str = "cpu", tool_points: bool = True, seed: int = 0,
                     robot: str = "panda") -> dict:  # fmt: skip
    """A checkpoint of a freshly initialised network (stage "init"): APG from scratch, tests."""
    from dataclasses import asdict

    import torch

    from elmp.policy.networks import build_network
    from elmp.policy.observation import ObservationBuilder
    from elmp.robot.description import get_robot
    from elmp.robot.model import RobotModel

    torch.manual_seed(seed)
    model = RobotModel(get_robot(robot))
    net = build_network(network, ObservationBuilder(model, observation, tool_points, goal_q=network.goal_q))
    return Checkpoint(
        stage="init", network=network.to_dict(), observation=asdict(observation),
        normalisation=normalisation(model, net), model=net.state_dict(), robot=robot, preset=preset,
        tool_points=tool_points, config={"seed": seed},
    ).to_dict()  # fmt: skip


def normalisation(model, net) -> dict:
    """The ``normalisation`` record of ``net`` on ``model`` (a RobotModel): its joint limits and
    the network's action scale."""
    return {"lower": model.lower.tolist(), "upper": model.upper.tolist(), "action_scale": net.action_scale.tolist()}
