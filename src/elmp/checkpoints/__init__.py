"""The model that ships inside the package: ``elmp demo``, ``elmp plan`` and ``elmp evaluate``
use it when no ``--checkpoint`` is given.

``elmp-cpu.pt`` is an inference-only checkpoint (``elmp.checkpoint/1`` without optimizer state) of
the ``cpu`` preset, trained by this repository's own pipeline; its ``provenance`` names the
training commands (``elmp ship --checkpoint X`` writes it, see
:func:`elmp.policy.checkpoint.ship_checkpoint`). ``python -m elmp.checkpoints`` prints what it
holds. ``elmp-cpu.npz`` beside it is the same model as numpy arrays, with which the hybrid plans
on the CPU without importing torch (:mod:`elmp.policy.bundle`; ``elmp ship`` writes both).
"""

from __future__ import annotations

import os
from importlib import resources

from elmp.errors import InputError

DEFAULT = "elmp-cpu.pt"


def shipped_path(name: str = DEFAULT) -> str:
    """Filesystem path of a shipped checkpoint (``elmp-cpu.pt`` by default)."""
    return str(resources.files(__name__).joinpath(name))


def default_checkpoint() -> str:
    """Path of the default shipped checkpoint; InputError ("checkpoint") when this install has none."""
    path = shipped_path()
    if not os.path.exists(path):
        raise InputError(
            f"this installation ships no default model ({path} is missing); pass --checkpoint CKPT", "checkpoint"
        )
    return path


def describe(path: str | None = None) -> str:
    """A few lines on a checkpoint: stage, step, preset, size, validation metrics, lineage."""
    from elmp.policy.checkpoint import lineage, load_checkpoint

    path = path or default_checkpoint()
    ck = load_checkpoint(path)
    prov = ck.get("provenance") or {}
    lines = [
        f"{path} ({os.path.getsize(path) / 2**20:.1f} MB): {ck.get('network', {}).get('kind')} network, "
        f"{ck.get('preset')} preset, stage {ck.get('stage')} step {ck.get('step')}",
    ]
    m = {k: v for k, v in (ck.get("metrics") or {}).items() if isinstance(v, (int, float))}
    if m:
        lines.append("metrics at save: " + ", ".join(f"{k} {v:.4g}" for k, v in sorted(m.items())))
    for st in prov.get("lineage") or lineage(ck):
        lines.append(f"  {st['stage']} to step {st['step']}: {st.get('command') or '(command not recorded)'}")
    if prov.get("note"):
        lines.append(f"note: {prov['note']}")
    cv = ck.get("code_version") or {}
    lines.append(f"trained with elmp {cv.get('package')} at commit {cv.get('commit')}")
    return "\n".join(lines)
