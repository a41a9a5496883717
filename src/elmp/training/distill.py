"""Teacher–student rounds: the network alone rolls out, the policy's test-time help labels.

``--planner policy`` is the network plus two exact, cheap corrections after each step: a final
approach to the goal configuration near the target (homing) and a bounded clearance projection
against a dense scene cloud. The network alone does not know what they know. A round distils
them into it, DAgger-style (Ross et al., 2011): the *student* (the network alone) rolls out on
sampled training problems; every state it visits is labelled with the configuration the
*teacher* (the same network with homing and projection, :func:`elmp.policy.rollout.rollout`
with ``teacher=True``) would step to from there; ``train-bc --labels`` then regresses the
network's step onto those labels, aggregated over all rounds so far, mixed with expert data::

    elmp teacher-labels --checkpoint S0.pt --n 1024 --seed 30001 --out r1.h5
    elmp train-bc --data expert.h5 --labels r1.h5 --init S0.pt --out S1.pt ...
    elmp teacher-labels --checkpoint S1.pt --n 1024 --seed 30002 --out r2.h5
    elmp train-bc --data expert.h5 --labels r1.h5 r2.h5 --init S1.pt --out S2.pt ...

A labels file is written in chunks of problems, each chunk an atomic shard beside the output
(``OUT.parts/``): a killed run resumes where it stopped, and refuses shards made with other
arguments (``force_new`` starts over). The assembled HDF5 holds, per labelled state, the state,
its label, its problem and step; per problem, its JSON, the seed of its observation constants
and whether the student reached the target.
"""

from __future__ import annotations

import json
import os
import shutil
from dataclasses import dataclass

import numpy as np

from elmp.errors import InputError
from elmp.protocol import MAX_STEPS

#: bump when the shard or file layout changes (old shards are then refused, not misread)
FORMAT = 1


@dataclass
class LabelConfig:
    """What ``elmp teacher-labels`` labels: problem ``i`` (0 ≤ i < n) is sampled in family
    ``envs[i % len(envs)]`` with seed ``seed`` (a training seed); ``chunk`` problems per rollout
    batch and shard."""

    out: str
    checkpoint: str | None = None  # None: the shipped model
    envs: tuple[str, ...] = ("tabletop", "cubby", "dresser")
    n: int = 1024
    seed: int = 30_000
    chunk: int = 64
    max_steps: int = MAX_STEPS
    threads: int | None = None
    clearance: dict | None = None  # ClearanceConfig fields (None: the planners' default)
    homing: dict | None = None  # HomingConfig fields (None: the planners' default)
    recovery: bool = False  # also label the hybrid's verified path from shortly before each student collision
    recovery_back: int = 3  # how many steps before the first colliding waypoint the recovery branches
    recovery_step: float = 0.066  # rad: the recovery path's largest joint step per label (the student's median)
    force_new: bool = False
    progress: bool = True

    def __post_init__(self):
        from elmp.problems.sampling import check_env
        from elmp.problems.seeds import HELDOUT, VALIDATION

        self.envs = tuple(self.envs)
        if not self.envs:
            raise InputError("name at least one family", "env")
        for e in self.envs:
            check_env(e)
            if e == "mixed":
                raise InputError("name the families (e.g. tabletop cubby dresser), not 'mixed'", "env")
        if not 1 <= int(self.n) <= 1_000_000:
            raise InputError(f"must be in 1..1000000, got {self.n!r}", "n")
        if not 1 <= int(self.chunk) <= 4096:
            raise InputError(f"must be in 1..4096, got {self.chunk!r}", "chunk")
        if not 1 <= int(self.max_steps) <= 10_000:
            raise InputError(f"must be in 1..10000, got {self.max_steps!r}", "max_steps")
        if not 0 <= int(self.recovery_back) <= 1000:
            raise InputError(f"must be in 0..1000, got {self.recovery_back!r}", "recovery_back")
        if not 0.001 <= float(self.recovery_step) <= 1.0:
            raise InputError(f"must be in [0.001, 1] rad, got {self.recovery_step!r}", "recovery_step")
        if int(self.seed) in VALIDATION or int(self.seed) in HELDOUT:
            raise InputError(f"seed {self.seed} is reserved for validation / held-out problems "
                             f"({VALIDATION.start}-{HELDOUT.stop - 1}); label training seeds", "seed")  # fmt: skip


def _teacher_configs(cfg: LabelConfig):
    from elmp.planning.policy import DEFAULT_CLEARANCE, DEFAULT_HOMING
    from elmp.policy.config import ClearanceConfig, HomingConfig

    clearance = DEFAULT_CLEARANCE if cfg.clearance is None else ClearanceConfig(**cfg.clearance)
    homing = DEFAULT_HOMING if cfg.homing is None else HomingConfig(**cfg.homing)
    return clearance, homing


def identity(cfg: LabelConfig, checkpoint_path: str) -> dict:
    """What makes two label runs the same run: a shard is reused only under an equal identity."""
    from elmp.policy.bundle import file_digest

    clearance, homing = _teacher_configs(cfg)
    ident = {
        "format": FORMAT, "checkpoint": file_digest(checkpoint_path)[:16], "envs": list(cfg.envs), "n": int(cfg.n),
        "seed": int(cfg.seed), "chunk": int(cfg.chunk), "max_steps": int(cfg.max_steps),
        "clearance": clearance.to_dict(), "homing": homing.to_dict(),
    }  # fmt: skip
    if cfg.recovery:  # (absent otherwise: runs without recovery keep the identity they had)
        ident["recovery"] = {"back": int(cfg.recovery_back), "step": float(cfg.recovery_step)}
    return ident


def _differing(old: dict, new: dict) -> list[str]:
    """The keys of two run identities whose values differ."""
    return sorted(k for k in set(old) | set(new) if old.get(k) != new.get(k))


def statics_seed(seed: int, i: int) -> int:
    """The seed of problem i's observation constants and teacher cloud (one integer, stored)."""
    return int(np.random.SeedSequence([int(seed), int(i), 7]).generate_state(1)[0])


def resample_steps(path: np.ndarray, step: float) -> np.ndarray:
    """The polyline ``path`` (T, dof) at equal spacing along it, no joint moving more than
    ``step`` rad between consecutive points; its first and last points kept."""
    from elmp.planning.postprocess import resample_polyline

    path = np.asarray(path, dtype=np.float64)
    length = float(np.abs(np.diff(path, axis=0)).max(axis=1).sum()) if len(path) > 1 else 0.0
    if length <= 0:
        return path[:1].copy()
    return resample_polyline(path, max(1, int(np.ceil(length / step - 1e-9))) + 1, norm="max")


@dataclass
class Recovery:
    """Where the student collides, the hybrid teaches the way out: branch ``back`` steps before
    the student's first colliding waypoint (the continuous verifier's), plan from there with
    ``planner`` (the hybrid: a verified path, whichever of its stages found it), and label the
    path's points, ``step`` rad apart, each with the next — states where the policy's own step
    (the first teacher) is what failed."""

    planner: object
    back: int = 3
    step: float = 0.066

    def branch(self, problem, configs: np.ndarray):
        """(the branch problem, its labelled states, their labels), or None: the student's path
        ``configs`` does not collide, or the hybrid finds no verified path from the branch."""
        import dataclasses

        from elmp.types import Trajectory
        from elmp.verification.verify import verify

        configs = np.asarray(configs, dtype=np.float64)
        if len(configs) < 2:
            return None
        t, _ = verify(problem, Trajectory(problem.id, configs, planner="network"))
        col = t.extras.get("collision")
        if t.extras.get("status") != "env_collision" or not col:
            return None
        # (the verifier bounds steps by splitting them; its waypoint counts the split path: map it back)
        b = max(0, _source_index(configs, np.asarray(t.configurations), int(col["waypoint"])) - int(self.back))
        branch = dataclasses.replace(problem, start=tuple(map(float, configs[b])))
        got = self.planner.plan_many([branch])[0]
        if not got.extras.get("success"):
            return None
        path = resample_steps(got.configurations, self.step)
        if len(path) < 2:
            return None
        return branch, path[:-1], path[1:]


def _source_index(configs: np.ndarray, bounded: np.ndarray, k: int) -> int:
    """The index in ``configs`` of the last of its waypoints at or before waypoint ``k`` of
    ``bounded`` (``configs`` with its long steps split: its waypoints in order, more between)."""
    k = min(max(0, k), len(bounded) - 1)
    d = np.abs(configs[:, None, :] - bounded[None, : k + 1, :]).max(-1)  # (T, k+1)
    hit = np.nonzero(d.min(1) < 1e-9)[0]
    return int(hit.max()) if len(hit) else 0


def label_chunk(policy, problems, seeds, clearance, homing, max_steps: int,
                recovery: Recovery | None = None) -> dict[str, np.ndarray]:  # fmt: skip
    """Roll the student out on ``problems`` and label its states -> the shard's arrays.

    Problems the policy cannot start (a colliding start, a target without collision-free IK) are
    kept with no states (``planned`` False) so that the shard accounts for every problem.
    ``recovery`` (optional): every student path that collides adds its :meth:`Recovery.branch`
    as one more problem of the shard (the branch's start, the same observation seed)."""
    from elmp.planning.policy import policy_statics
    from elmp.policy.observation import stack_statics
    from elmp.policy.rollout import rollout

    builder = policy.builder
    got = [policy_statics(builder, p, s)[0] for p, s in zip(problems, seeds)]  # (as --planner policy does)
    live = [k for k, st in enumerate(got) if st is not None]
    prepared = [got[k] for k in live]
    dof = builder.model.robot.dof
    states, labels, owner, steps = [np.zeros((0, dof))], [np.zeros((0, dof))], [np.zeros(0, np.int64)], [
        np.zeros(0, np.int64)]  # fmt: skip
    reached = np.zeros(len(problems), dtype=bool)
    if live:
        statics = stack_statics(prepared, device=builder.model.device)
        r = rollout(policy.net, builder, [problems[k] for k in live], max_steps, statics=statics,
                    clearance=clearance, clearance_seeds=[seeds[k] for k in live], homing=homing,
                    teacher=True)  # fmt: skip
        for i, k in enumerate(live):
            L = np.asarray(r.labels[i], dtype=np.float64)
            states.append(np.asarray(r.configurations[i][: len(L)], dtype=np.float64))
            labels.append(L)
            owner.append(np.full(len(L), k, dtype=np.int64))
            steps.append(np.arange(len(L), dtype=np.int64))
            reached[k] = bool(r.reached[i])
    planned = np.zeros(len(problems), dtype=bool)
    planned[live] = True
    problems, seeds = list(problems), list(seeds)
    if recovery is not None and live:
        extra = [recovery.branch(problems[k], r.configurations[i]) for i, k in enumerate(live)]
        for i, k in enumerate(live):
            if extra[i] is None:
                continue
            branch, S, L = extra[i]
            row = len(problems)
            problems.append(branch), seeds.append(seeds[k])
            states.append(S), labels.append(L)
            owner.append(np.full(len(L), row, dtype=np.int64)), steps.append(np.arange(len(L), dtype=np.int64))
        added = len(problems) - len(planned)
        reached = np.concatenate([reached, np.ones(added, dtype=bool)])
        planned = np.concatenate([planned, np.ones(added, dtype=bool)])
    return {
        "states": np.concatenate(states), "labels": np.concatenate(labels), "problem": np.concatenate(owner),
        "step": np.concatenate(steps), "reached": reached, "planned": planned,
        "statics_seed": np.asarray(seeds, dtype=np.int64),
        "problem_json": np.frombuffer(json.dumps([p.to_dict() for p in problems]).encode(), dtype=np.uint8),
    }  # fmt: skip


def make_labels(cfg: LabelConfig) -> dict:
    """Write (or resume) the labels file of ``cfg``, on problems of the student's robot; returns a
    summary dict."""
    from elmp.checkpoints import shipped_path
    from elmp.policy.checkpoint import load_checkpoint
    from elmp.robot.description import use_robot

    ck = cfg.checkpoint or shipped_path()
    if not os.path.isfile(ck):
        raise InputError(f"{ck} is not a file", "checkpoint")
    loaded = load_checkpoint(ck)
    with use_robot(loaded.get("robot", "panda")):
        return _make_labels(cfg, ck, loaded)


def _make_labels(cfg: LabelConfig, ck: str, loaded: dict) -> dict:
    """:func:`make_labels` of the student checkpoint file ``ck`` (``loaded``: its contents)."""
    import time

    from elmp.cache import load_npz, save_npz
    from elmp.files import atomic_write_text
    from elmp.policy.checkpoint import load_policy
    from elmp.problems.sampling import sample_problem_at
    from elmp.problems.seeds import check_training_ids
    from elmp.runtime import torch_threads

    ident = identity(cfg, ck)
    parts = cfg.out + ".parts"
    id_path = os.path.join(parts, "identity.json")
    if os.path.isdir(parts) and cfg.force_new:
        shutil.rmtree(parts)
    if os.path.exists(cfg.out) and not os.path.isdir(parts) and not cfg.force_new:
        diff = _differing(_finished(cfg.out) or {}, ident)  # the same run finished: nothing to do; another: refused
        if diff:
            raise InputError(f"{cfg.out} holds another run ({', '.join(diff)} differ); pass --force-new to replace "
                             "it", "out")  # fmt: skip
        return dict(_summary(cfg.out), resumed_chunks=-(-int(cfg.n) // int(cfg.chunk)))
    os.makedirs(parts, exist_ok=True)
    if os.path.exists(id_path):
        with open(id_path, encoding="utf-8") as f:
            diff = _differing(json.load(f), ident)
        if diff:
            raise InputError(f"{parts} holds shards of another run ({', '.join(diff)} differ); pass --force-new to "
                             "start over", "out")  # fmt: skip
    else:
        atomic_write_text(id_path, json.dumps(ident, indent=1))
    clearance, homing = _teacher_configs(cfg)
    policy = load_policy(loaded)
    if not getattr(policy.builder, "goal_q", False) and homing.active:
        homing = None  # (a network without the goal configuration never homes, as in the planners)
    recovery = None
    if cfg.recovery:
        from elmp.planning.registry import get_planner

        recovery = Recovery(get_planner("hybrid", checkpoint=ck), int(cfg.recovery_back), float(cfg.recovery_step))
    n_chunks = -(-int(cfg.n) // int(cfg.chunk))
    t0, done_before = time.perf_counter(), 0
    with torch_threads(cfg.threads):
        for c in range(n_chunks):
            path = os.path.join(parts, f"chunk-{c:05d}.npz")
            if load_npz(path) is not None:
                done_before += 1
                continue
            idx = range(c * cfg.chunk, min(cfg.n, (c + 1) * cfg.chunk))
            problems = [sample_problem_at(cfg.envs[i % len(cfg.envs)], cfg.seed, i) for i in idx]
            check_training_ids([p.id for p in problems], "teacher-label problems")
            arrays = label_chunk(policy, problems, [statics_seed(cfg.seed, i) for i in idx], clearance, homing,
                                 cfg.max_steps, recovery)  # fmt: skip
            save_npz(path, arrays)
            if cfg.progress:
                el = time.perf_counter() - t0
                extra = len(arrays["reached"]) - len(problems)
                rec = f", {extra} recovery paths" if cfg.recovery else ""
                print(f"chunk {c + 1}/{n_chunks}: {len(arrays['states'])} states, reached "
                      f"{int(arrays['reached'][: len(problems)].sum())}/{len(problems)}{rec} ({el:.0f} s)",
                      flush=True)  # fmt: skip
    summary = assemble(cfg.out, parts, n_chunks, ident)
    summary["resumed_chunks"] = done_before
    return summary


def assemble(out: str, parts: str, n_chunks: int, ident: dict) -> dict:
    """Join the shards into ``out`` (HDF5, atomically); the shards are removed afterwards."""
    import h5py

    from elmp.cache import load_npz
    from elmp.files import atomic_h5

    S, L, P, T, R, PL, SS, PJ = [], [], [], [], [], [], [], []
    base = 0
    for c in range(n_chunks):
        a = load_npz(os.path.join(parts, f"chunk-{c:05d}.npz"))
        if a is None:
            raise InputError(f"shard {c} of {parts} is missing or unreadable; rerun to resume", "out")
        S.append(a["states"]), L.append(a["labels"]), P.append(a["problem"] + base), T.append(a["step"])
        R.append(a["reached"]), PL.append(a["planned"]), SS.append(a["statics_seed"])
        PJ.extend(json.loads(a["problem_json"].tobytes().decode()))
        base += len(a["reached"])
    blobs = [json.dumps(d).encode() for d in PJ]
    offsets = np.concatenate([[0], np.cumsum([len(b) for b in blobs])]).astype(np.int64)

    with atomic_h5(out) as h:
        h["states"], h["labels"] = np.concatenate(S), np.concatenate(L)
        h["problem"], h["step"] = np.concatenate(P), np.concatenate(T)
        h["reached"], h["planned"] = np.concatenate(R), np.concatenate(PL)
        h["statics_seed"] = np.concatenate(SS)
        h["problem_json"] = np.frombuffer(b"".join(blobs), dtype=np.uint8)
        h["problem_offsets"] = offsets
        h["problem_id"] = np.array([d["id"] for d in PJ], dtype=h5py.string_dtype())
        h.attrs["kind"] = "elmp-teacher-labels"
        h.attrs["identity"] = json.dumps(ident)
    shutil.rmtree(parts, ignore_errors=True)
    return _summary(out)


def _finished(path: str) -> dict | None:
    """The identity a finished labels file records (None: not a labels file)."""
    import h5py

    try:
        with h5py.File(path, "r") as f:
            if f.attrs.get("kind") != "elmp-teacher-labels":
                return None
            return json.loads(f.attrs["identity"])
    except (OSError, KeyError, ValueError):
        return None


def _summary(path: str) -> dict:
    import h5py

    with h5py.File(path, "r") as f:
        return {"out": path, "problems": int(len(f["reached"])), "planned": int(f["planned"][:].sum()),
                "reached": int(f["reached"][:].sum()), "states": int(len(f["states"]))}  # fmt: skip


class Labels:
    """The labelled states of one or more labels files, aggregated (DAgger's dataset): ``states``,
    ``labels`` (N, dof) float64; ``problem`` (N,) the row in ``problems`` of each state."""

    def __init__(self, paths):
        import h5py

        from elmp.types import Problem

        S, L, P, ST, self.problems, self.seeds = [], [], [], [], [], []
        for path in paths:
            if not os.path.isfile(path):
                raise InputError(f"{path} is not a file", "labels")
            try:
                f = h5py.File(path, "r")
            except OSError:
                raise InputError(f"{path} is not a readable HDF5 file", "labels") from None
            with f:
                if f.attrs.get("kind") != "elmp-teacher-labels":
                    raise InputError(f"{path} is not an elmp teacher-labels file (elmp teacher-labels)", "labels")
                buf, off = f["problem_json"][:].tobytes(), f["problem_offsets"][:]
                base = len(self.problems)
                self.problems += [Problem.from_dict(json.loads(buf[off[i] : off[i + 1]].decode()))
                                  for i in range(len(off) - 1)]  # fmt: skip
                self.seeds += [int(s) for s in f["statics_seed"][:]]
                S.append(f["states"][:]), L.append(f["labels"][:]), P.append(f["problem"][:] + base)
                ST.append(f["step"][:])
        self.states = np.concatenate(S).astype(np.float64)
        self.labels = np.concatenate(L).astype(np.float64)
        self.problem = np.concatenate(P).astype(np.int64)
        self.step = np.concatenate(ST).astype(np.int64)
        order = np.lexsort((self.step, self.problem))  # each problem's states together, in step order
        self.states, self.labels, self.problem, self.step = (a[order] for a in (self.states, self.labels, self.problem,
                                                                               self.step))  # fmt: skip
        if not len(self.states):
            raise InputError("the labels files hold no labelled state", "labels")
        from elmp.problems.seeds import check_training_ids

        check_training_ids([p.id for p in self.problems], "teacher labels")

    def __len__(self) -> int:
        return len(self.states)

    def corrective(self, tol: float = 1e-4) -> np.ndarray:
        """(N,) bool: the states where the teacher's label differs from the student's own next
        state (by more than ``tol`` rad in some joint) — where the projection or homing stepped in.
        A state whose next state was not recorded (the last of its run) is not."""
        same = (self.problem[1:] == self.problem[:-1]) & (self.step[1:] == self.step[:-1] + 1)
        out = np.zeros(len(self.states), dtype=bool)
        out[:-1] = same & (np.abs(self.labels[:-1] - self.states[1:]).max(-1) > tol)
        return out

    def bank(self, builder) -> dict:
        """Every problem's observation constants, from the seeds the student saw them with."""
        from elmp.policy.observation import stack_statics

        used = np.unique(self.problem)
        rows = {int(k): builder.statics(self.problems[k], np.random.default_rng(self.seeds[k])) for k in used}
        filler = next(iter(rows.values()))  # (problems without states are never indexed; any constants fill their row)
        return stack_statics([rows.get(k, filler) for k in range(len(self.problems))])

    def tensors(self, builder, device, focus: float = 0.0, scenes: bool = False) -> LabelTensors:
        """The states, labels and observation constants on ``device``, for training; ``focus``:
        the corrective states (:meth:`corrective`) weigh ``1 + focus`` in the loss, the others 1;
        ``scenes``: also every problem's obstacles, packed (for a clearance term)."""
        import torch

        packed = None
        if scenes:
            from elmp.geometry.sdf import pack_scenes

            packed = pack_scenes([p.scene for p in self.problems], device=device)

        _, first, count = np.unique(self.problem, return_index=True, return_counts=True)  # (grouped by problem)
        w = 1.0 + float(focus) * self.corrective() if focus else np.ones(len(self.states))
        return LabelTensors(
            q=torch.as_tensor(self.states, dtype=torch.float32, device=device),
            y=torch.as_tensor(self.labels, dtype=torch.float32, device=device),
            problem=torch.as_tensor(self.problem, dtype=torch.long, device=device),
            bank={k: v.to(device) for k, v in self.bank(builder).items()},
            starts=torch.as_tensor(first), counts=torch.as_tensor(count),
            weight=torch.as_tensor(w, dtype=torch.float32, device=device), scenes=packed,
        )  # fmt: skip


#: labelled states per problem in a label batch: a batch encodes each of its problems' scenes once
STATES_PER_PROBLEM = 32


@dataclass
class LabelTensors:
    """:class:`Labels` for training: ``q``, ``y`` (N, dof) states and labels, ``problem`` (N,) their
    row in ``bank`` (the observation constants, one row per problem); ``starts`` / ``counts`` each
    problem's run of states."""

    q: object
    y: object
    problem: object
    bank: dict
    starts: object
    counts: object
    weight: object = None  # (N,) each state's weight in the loss (None: 1)
    scenes: object = None  # PackedScenes, one row per problem (None: not packed)

    def batch(self, n: int, seed: int, step: int):
        """Which states step ``step`` trains on: (n,) indices, :data:`STATES_PER_PROBLEM` from each
        of ``n / STATES_PER_PROBLEM`` problems, drawn from (seed, step) so a resumed run draws the
        same."""
        import torch

        g = torch.Generator().manual_seed(seed * 1_000_003 + step + 7_919)
        per = min(STATES_PER_PROBLEM, n)
        k = torch.randint(0, len(self.starts), (max(1, n // per),), generator=g)
        u = torch.rand(len(k), per, generator=g)
        c = self.counts[k, None]
        return (self.starts[k, None] + (u * c).long().clamp_max(c - 1)).reshape(-1).to(self.q.device)


def summary_line(s: dict) -> str:
    return (f"wrote {s['out']}: {s['states']} labelled states of {s['planned']}/{s['problems']} problems (the "
            f"student reached {s['reached']}); {s['resumed_chunks']} chunks resumed")  # fmt: skip


__all__ = [
    "FORMAT",
    "LabelConfig",
    "LabelTensors",
    "Labels",
    "Recovery",
    "assemble",
    "identity",
    "label_chunk",
    "make_labels",
    "resample_steps",
    "statics_seed",
]
