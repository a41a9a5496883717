"""Checkpoints: weights + full configuration + normalisation + code version, one file, atomic.

A checkpoint is a plain dict saved with ``torch.save`` and read with ``weights_only=True`` (no
pickled code runs on load):

- ``format`` "elmp.checkpoint/1", ``stage`` ("bc" | "apg"), ``step``, ``epoch``;
- ``network`` (NetworkConfig as a dict), ``preset`` (name), ``observation`` (point counts),
  ``tool_points`` (observation mode), ``config`` (the stage's config as a dict);
- ``normalisation``: joint ``lower`` / ``upper`` (q → [−1, 1]) and ``action_scale``;
- ``model`` (state_dict), ``optimizer``, ``rng`` (torch CPU RNG state), ``metrics``;
- ``code_version``: package version and, when run from a git checkout, the commit.
"""

from __future__ import annotations

import os
import subprocess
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


def save_checkpoint(path: str, payload: dict) -> None:
    """Write atomically: a reader (or a kill) never sees a half-written file."""
    payload = dict(payload, format=FORMAT, code_version=code_version())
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
    builder = ObservationBuilder(model, obs, tool_points=ck.get("tool_points", True))
    net = PolicyNet(NetworkConfig.from_dict(ck["network"]), builder.segments).to(device=device, dtype=dtype)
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
