"""Checkpoints: weights + full configuration + normalisation + code version, one file, atomic.

A checkpoint is a plain dict saved with ``torch.save`` and read with ``weights_only=True`` (no
pickled code runs on load):

- ``format`` "elmp.checkpoint/1", ``stage`` ("bc" | "apg"), ``step``, ``epoch``;
- ``network`` (NetworkConfig as a dict), ``preset`` (name), ``observation`` (point counts),
  ``tool_points`` (observation mode), ``config`` (the stage's config as a dict);
- ``normalisation``: joint ``lower`` / ``upper`` (q → [−1, 1]) and ``action_scale``;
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
from functools import lru_cache

import torch

from elmp.errors import InputError

FORMAT = "elmp.checkpoint/1"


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
            "normalisation", "model", "metrics", "init", "data", "code_version")  # fmt: skip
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
    return out


def save_checkpoint(path: str, payload: dict) -> None:
    """Write atomically: a reader (or a kill) never sees a half-written file."""
    payload = dict(payload, format=FORMAT)
    payload.setdefault("code_version", code_version())
    d = os.path.dirname(os.path.abspath(path))
    os.makedirs(d, exist_ok=True)
    tmp = f"{path}.{os.getpid()}.tmp"
    torch.save(payload, tmp)
    os.replace(tmp, path)


def load_checkpoint(path: str, map_location="cpu") -> dict:
    if not os.path.exists(path):
        raise InputError(f"checkpoint {path} does not exist", "checkpoint")
    try:
        ck = torch.load(path, map_location=map_location, weights_only=True)
    except Exception as e:  # a truncated or foreign file: say so, not a pickle traceback
        raise InputError(f"{path} is not a readable elmp checkpoint ({type(e).__name__}: {e})", "checkpoint") from e
    fmt = ck.get("format") if isinstance(ck, dict) else None
    if fmt != FORMAT:
        raise InputError(f"{path} is not an elmp checkpoint (format {fmt!r})", "checkpoint")
    return ck


def policy_from_checkpoint(ck: dict | str, device="cpu", dtype=torch.float32):
    """-> (PolicyNet in eval mode, ObservationBuilder) restored from a checkpoint (dict or path)."""
    from elmp.policy.networks import NetworkConfig, PolicyNet
    from elmp.policy.observation import ObservationBuilder
    from elmp.presets import ObservationPreset
    from elmp.robot.model import RobotModel

    if isinstance(ck, str):
        ck = load_checkpoint(ck, map_location=device)
    obs = ObservationPreset(**ck["observation"])
    model = RobotModel(dtype=dtype, device=device)
    cfg = NetworkConfig.from_dict(ck["network"])
    builder = ObservationBuilder(model, obs, tool_points=ck.get("tool_points", True), goal_q=cfg.goal_q)
    net = PolicyNet(cfg, builder.segments).to(device=device, dtype=dtype)
    net.load_state_dict(ck["model"])
    net.eval()
    return net, builder


def fresh_checkpoint(network, observation, preset: str = "cpu", tool_points: bool = True, seed: int = 0) -> dict:
    """A checkpoint of a freshly initialised network (stage "init"): APG from scratch, tests."""
    from dataclasses import asdict

    from elmp.policy.networks import PolicyNet
    from elmp.robot.description import panda

    torch.manual_seed(seed)
    net = PolicyNet(network, (observation.n_robot, observation.n_scene, observation.n_target))
    robot = panda()
    return {
        "format": FORMAT,
        "stage": "init",
        "step": 0,
        "network": network.to_dict(),
        "preset": preset,
        "observation": asdict(observation),
        "tool_points": tool_points,
        "config": {"seed": seed},
        "normalisation": {
            "lower": robot.lower.tolist(),
            "upper": robot.upper.tolist(),
            "action_scale": net.action_scale.tolist(),
        },
        "model": net.state_dict(),
    }
