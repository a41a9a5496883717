"""The policy without torch: a ``local`` network's weights as numpy arrays, for planning on the CPU.

Importing torch costs ~2 s, most of a cold ``elmp plan`` (``reports/speed``). Planning with a
``local`` network on the CPU needs none of it: the step already runs in compiled numpy
(:class:`~elmp.policy.fast.NumpyStep`), and so can the once-per-problem encoding. A **bundle** is
the inference part of a checkpoint as arrays — the step's packed weights, the encoder's (the token
set abstraction, the token and position projections, the tool PointNet), the observation's sizes,
joint normalisation and the gripper's target points — in one ``.npz`` beside the data it came from,
with the SHA-1 of the checkpoint file it was made from: a bundle is used only for that very file.

- ``elmp ship`` writes it beside the checkpoint it ships (``elmp-cpu.npz`` beside ``elmp-cpu.pt``;
  a test checks that the shipped one is the checkpoint's);
- any other checkpoint's is written to the cache the first time a planner loads it with torch,
  so later processes plan without torch.

:class:`NumpyPolicy` is the bundle loaded: ``context`` (the encoding, numpy) and the step through
:class:`~elmp.policy.fast.NumpyStep`; its ``model`` (:class:`RobotTables`) holds what the numpy
path reads of the robot and builds the torch :class:`~elmp.robot.model.RobotModel` only when
something else asks (the optimizer, the sphere screening of several rollouts). Equal to the torch
policy to float32 rounding (tested).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
from dataclasses import dataclass

import numpy as np

from elmp.robot.tables import RobotTables, robot_tables

#: the arrays of :func:`~elmp.policy.fast.pack_mlps`, in its order
PACK = ("ranges", "kinds", "ip", "fp", "w_oi", "w_io", "woff", "vec", "voff")

#: bump when the arrays or their meaning change (an older bundle is then rebuilt, never misread);
#: a network with the look-ahead writes LOOK_FORMAT, which a reader from before it rejects (it
#: would step without the look-ahead), and every other network FORMAT, as before
FORMAT = "elmp.numpy-policy/1"
LOOK_FORMAT = "elmp.numpy-policy/2"


def file_digest(path: str) -> str:
    """SHA-1 of a file's bytes (hex)."""
    h = hashlib.sha1()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


@dataclass
class NumpyBuilder:
    """The observation side of a :class:`NumpyPolicy`: ``statics(problem, rng)`` as
    :meth:`~elmp.policy.observation.ObservationBuilder.statics` (the same numpy function)."""

    model: RobotTables
    obs: object  # ObservationPreset
    gripper_tcp: np.ndarray
    tool_points: bool
    goal_q: bool

    def statics(self, problem, rng: np.random.Generator):
        from elmp.policy.observation import problem_statics

        return problem_statics(problem, self.obs, rng, self.gripper_tcp, self.tool_points, self.goal_q)


class NumpyPolicy:
    """A ``local`` policy from a bundle (see the module docstring): ``weights`` the step's arrays
    (:class:`~elmp.policy.fast.NumpyStep` reads them), ``context(statics)`` the encoding of a list
    of :class:`~elmp.policy.observation.Statics` -> the step's context arrays, ``info`` the
    checkpoint's stage, step, kind and robot, ``checkpoint`` the file it came from."""

    local = True

    def __init__(self, arrays: dict, checkpoint: str | None = None):
        from elmp.policy.fast import EXACT_KEYS, JACOBIAN_KEYS, NO_EXACT, NO_JACOBIAN, io_from_oi, no_look
        from elmp.policy.presets import ObservationPreset
        from elmp.robot.description import get_robot

        meta = json.loads(bytes(arrays["meta"]).decode())
        self.info, self.checkpoint = meta["info"], checkpoint
        self.model = robot_tables(get_robot(meta["info"].get("robot", "panda")))
        self.builder = NumpyBuilder(self.model, ObservationPreset(**meta["observation"]), arrays["gripper_tcp"],
                                    bool(meta["tool_points"]), bool(meta["goal_q"]))  # fmt: skip
        self._sa = meta["tokens"]  # n_tokens, radius, k
        # the step's 4 stacks, then the encoder's 4 (token SA mlp, token proj, xyz proj, tool), then the
        # Jacobian head's MLP push where it has one (8), then the look-ahead's MLP where it has one (9, or
        # 8 beside a linear push): the step reads stacks 0-3 and those last ones
        m = meta["mlps"]
        a = {k: arrays[f"mlp_{k}"] for k in PACK if k != "w_io"}
        a["w_io"] = io_from_oi(a["kinds"], a["ip"], a["woff"], a["w_oi"])
        pack = tuple(a[k] for k in PACK)
        self._pack = pack
        step = [0, 1, 2, 3, 8] if m.get("push_h") else [0, 1, 2, 3]
        if "look_embed" in arrays:  # (the look-ahead's MLP: the last stack packed, the step's last)
            step.append(len(pack[0]) - 1)
        self.weights = {
            "kp_frame": arrays["kp_frame"].astype(np.int64), "kp_centres": arrays["kp_centres"],
            "kp_radius": arrays["kp_radius"], "tcp": int(m["tcp"]), "n_tool": int(m["n_tool"]), "k": int(m["k"]),
            "clear_w": arrays["clear_w"], "xyz_w": arrays["xyz_w"], "kp_embed": arrays["kp_embed"],
            "mlps": (pack[0][step], *pack[1:]), "action_scale": arrays["action_scale"], "goal_q": bool(meta["goal_q"]),
            "lo": arrays["lo"], "span": arrays["span"],
        }  # fmt: skip
        has_head = "push_w" in arrays
        self.weights.update({k: arrays[k] for k in JACOBIAN_KEYS} if has_head else NO_JACOBIAN, jac=has_head)
        if has_head:  # (bundles before push_hidden / push_scale: a linear push, scale 1)
            self.weights.update(push_h=bool(m.get("push_h", False)), push_normal=bool(m.get("push_normal", False)),
                                push_scale=np.float32(m.get("push_scale", 1.0)))  # fmt: skip
        exact = "exact_w" in arrays  # (a bundle without them: a network without exact_clearance)
        self.weights.update({k: arrays[k] for k in EXACT_KEYS} if exact else NO_EXACT, exact=exact)
        if "look_embed" in arrays:  # (the look-ahead: its MLP the step's last stack, the FK the robot's)
            from elmp.robot.compiled import kin_arrays

            self.weights.update(look=True, look_target=bool(m["look_target"]), look_n=int(m.get("look_steps", 1)),
                                look_i=len(step) - 1,
                                look_embed=arrays["look_embed"], kin=kin_arrays(self.model.robot))  # fmt: skip
        else:
            self.weights.update(no_look())

    def _mlp(self, x: np.ndarray, stack: int) -> np.ndarray:
        from elmp.policy.fast import _mlp

        r = self._pack[0][stack]
        return _mlp(np.ascontiguousarray(x, dtype=np.float32), r[0], r[1], *self._pack[1:])

    def context(self, statics) -> dict[str, np.ndarray]:
        """The per-problem context of :meth:`~elmp.policy.networks.Policy.context` for the
        :class:`~elmp.policy.observation.Statics` ``statics`` (B rows), as float32 arrays."""
        from elmp.policy.fast import ball_query_kernel

        scene = np.ascontiguousarray(np.stack([s.scene for s in statics]), dtype=np.float32)  # (B, N, 3)
        B, N = scene.shape[:2]
        S = min(int(self._sa["n_tokens"]), N)
        txyz = np.ascontiguousarray(scene[:, :S])
        k = int(self._sa["k"])
        idx = np.empty((B, S, k), dtype=np.int64)
        ball_query_kernel(txyz, scene, np.float32(float(self._sa["radius"]) ** 2), idx)
        rel = scene[np.arange(B)[:, None, None], idx] - txyz[:, :, None]  # (B, S, k, 3)
        f = self._mlp(rel.reshape(-1, 3), 4)
        tfeat = f.reshape(B, S, k, -1).max(2)  # (B, S, C)
        tool = np.stack([s.tool_tcp for s in statics]).astype(np.float32)
        has = np.array([s.has_tool for s in statics], dtype=np.float32)
        tool_f = self._mlp(tool.reshape(-1, 3), 7).reshape(B, tool.shape[1], -1).max(1) * has[:, None]
        token_feat = self._mlp(tfeat.reshape(B * S, -1), 5) + self._mlp(txyz.reshape(B * S, 3), 6)
        ctx = {
            "token_xyz": txyz, "token_feat": token_feat.reshape(B, S, -1), "scene_feat": tfeat.max(1),
            "tool_feat": np.concatenate([tool_f, np.stack([s.tool_box for s in statics]).astype(np.float32)], -1),
            "tool_tcp": tool, "has_tool": has, "pose": np.stack([s.pose for s in statics]).astype(np.float32),
        }  # fmt: skip
        if self.weights["exact"]:  # (each keypoint's nearest scene point: the cloud and its tokens' cells)
            from elmp.policy.fast import token_cells_np

            ctx.update(scene=scene, cells=token_cells_np(scene, S))
        if self.weights["goal_q"]:
            g = np.stack([s.goal_q for s in statics]).astype(np.float32)
            ctx["goal_norm"] = (2 * (g - self.weights["lo"]) / self.weights["span"] - 1).astype(np.float32)
        return ctx


def bundle_arrays(policy, info: dict) -> dict[str, np.ndarray] | None:
    """The bundle of ``policy`` (a torch :class:`~elmp.policy.networks.Policy`), or None when its
    network has no numpy form (another kind, not float32 on the CPU).
    ``info``: stage, step, network kind and robot, recorded (with ``source``, the file's digest)."""
    from elmp.policy.fast import EXACT_KEYS, JACOBIAN_KEYS, LOOK_KEYS, _weights, pack_mlps, step_stacks, supports

    net = getattr(policy.net, "module", policy.net)
    if not policy.local or not supports(net):
        return None
    b = policy.builder
    w = _weights(net, b)
    steps = step_stacks(net)
    pack = pack_mlps([*steps[:4], net.tokens.mlp, net.token_proj, net.xyz_proj, net.tool_encoder, *steps[4:]])
    o = net.opts
    meta = {
        "format": LOOK_FORMAT if w["look"] else FORMAT, "info": info, "observation": dataclasses.asdict(b.obs),
        "tool_points": bool(b.tool_points), "goal_q": bool(b.goal_q),
        "tokens": {"n_tokens": int(o.n_tokens), "radius": float(o.token_radius), "k": int(o.token_k)},
        "mlps": {"tcp": w["tcp"], "n_tool": w["n_tool"], "k": w["k"]},
    }  # fmt: skip
    if w["push_h"] or float(w["push_scale"]) != 1.0:  # (absent: a linear push at scale 1, as bundles before)
        meta["mlps"].update(push_h=bool(w["push_h"]), push_normal=bool(w["push_normal"]),
                            push_scale=float(w["push_scale"]))  # fmt: skip
    out = {f"mlp_{k}": v for k, v in zip(PACK, pack) if k != "w_io"}  # (w_io: the transposes, made on loading)
    out.update({k: w[k] for k in ("kp_frame", "kp_centres", "kp_radius", "clear_w", "xyz_w", "kp_embed",
                                  "action_scale", "lo", "span")})  # fmt: skip
    if w["jac"]:  # (a bundle without them: a network without the Jacobian head)
        out.update({k: w[k] for k in JACOBIAN_KEYS})
    if w["exact"]:
        out.update({k: w[k] for k in EXACT_KEYS})
    if w["look"]:  # (a bundle without it: a network without the look-ahead)
        out.update({k: w[k] for k in LOOK_KEYS})
        meta["mlps"].update(look_target=bool(w["look_target"]), look_steps=int(w["look_n"]))
    out["gripper_tcp"] = np.asarray(b.gripper_tcp, dtype=np.float64)
    out["meta"] = np.frombuffer(json.dumps(meta).encode(), dtype=np.uint8)
    return out


def beside_path(checkpoint: str) -> str:
    """Where a checkpoint's bundle lies beside it (``X.pt`` -> ``X.npz``): ``elmp ship`` writes
    it there (the shipped model's ships so); any other is cached (:func:`numpy_policy_of`)."""
    root, ext = os.path.splitext(checkpoint)
    return (root if ext == ".pt" else checkpoint) + ".npz"


def _cached_path(digest: str) -> str:
    from elmp.cache import cache_dir

    return os.path.join(cache_dir("policies"), f"policy-{digest[:20]}.npz")


def load_bundle(checkpoint: str) -> NumpyPolicy | None:
    """The :class:`NumpyPolicy` of the checkpoint file ``checkpoint`` from its bundle (shipped
    beside it or cached), without torch; None when there is none for this very file (or it is of
    another format): the caller loads the checkpoint with torch."""
    from elmp.cache import load_npz

    if not os.path.isfile(checkpoint):
        return None
    digest = file_digest(checkpoint)
    for path in (beside_path(checkpoint), _cached_path(digest)):
        arrays = load_npz(path) if os.path.isfile(path) else None
        if arrays is None or "meta" not in arrays:
            continue
        meta = json.loads(bytes(arrays["meta"]).decode())
        if meta.get("format") in (FORMAT, LOOK_FORMAT) and meta["info"].get("source") == digest:
            return NumpyPolicy(arrays, checkpoint)
    return None


def bundle_info(ck: dict) -> dict:
    """What a bundle records of the checkpoint ``ck`` it came from (a planner's ``info``)."""
    return {"stage": ck.get("stage"), "step": ck.get("step"), "network_kind": ck.get("network", {}).get("kind"),
            "robot": ck.get("robot", "panda")}  # fmt: skip


def numpy_policy_of(policy, checkpoint: str, ck: dict, path: str | None = None) -> NumpyPolicy | None:
    """The :class:`NumpyPolicy` of ``policy`` (the torch policy loaded from the file
    ``checkpoint``, whose contents are ``ck``), its bundle written to ``path`` (default: the cache,
    so that the next process plans without torch; a cache that cannot be written is skipped), or
    None when its network has no numpy form."""
    from elmp.cache import save_npz

    info = {**bundle_info(ck), "source": file_digest(checkpoint)}
    arrays = bundle_arrays(policy, info)
    if arrays is None:
        return None
    try:
        save_npz(path or _cached_path(info["source"]), arrays)
    except OSError:
        if path is not None:
            raise
    return NumpyPolicy(arrays, checkpoint)


__all__ = [
    "FORMAT",
    "LOOK_FORMAT",
    "NumpyPolicy",
    "RobotTables",
    "beside_path",
    "bundle_arrays",
    "bundle_info",
    "file_digest",
    "load_bundle",
    "numpy_policy_of",
]
