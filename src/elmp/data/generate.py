"""Expert data at scale: K worker processes plan problems; the main process writes HDF5 shards.

Tasks are numbered 0..n−1 (a problem of a problem file, or problem i of an (env, seed) sampling
spec, drawn inside the worker). Each result — a trajectory or a rejection with its reason — is
buffered by the main process and written in shards of ``shard_size`` tasks to
``OUT.parts/shard-*.h5``, each shard atomically (temporary file, fsync, ``os.replace``). So after
``kill -9`` at any moment every shard on disk is complete, and a rerun of the same command skips
exactly the tasks found in the shards (and in ``OUT`` itself): nothing is lost, nothing is
duplicated. When all tasks are done the shards are merged into ``OUT`` (again atomically) and
removed.

The planners run only in worker processes, which end with ``os._exit`` after flushing
(``ompl==1.7.0``, the release that binds AIT*, crashes at interpreter exit).

File layout (``elmp.expert/1``), one row per successful task unless noted:
``trajectories`` float32 (N, T, dof) · ``index`` int64 task number · ``problem_id`` str ·
``dt``, ``plan_time_s``, ``total_time_s``, ``length``, ``raw_length`` float64 · ``seed`` int64 ·
``planner`` str · ``problem_json`` uint8 (all problems' JSON concatenated) with
``problem_offsets`` int64 (N+1) · group ``rejected`` with ``index``, ``problem_id``, ``reason``
(one row per rejected task) · attrs ``format``, ``code_version``, ``config`` (JSON).
"""

from __future__ import annotations

import contextlib
import dataclasses
import glob
import json
import os
import time
import uuid
from collections import Counter
from dataclasses import dataclass, field

import numpy as np

from elmp.errors import InputError
from elmp.planning.ompl import PLANNERS, PlannerConfig

FORMAT = "elmp.expert/1"


def code_version() -> str:
    from elmp import __version__

    try:
        import subprocess

        rev = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"],
            capture_output=True,
            text=True,
            timeout=5,
            cwd=os.path.dirname(__file__),
        ).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        rev = ""
    return f"{__version__}+{rev}" if rev else __version__


@dataclass(frozen=True)
class SampleSpec:
    """Problems drawn on the fly inside the workers: problem i of (env, seed)."""

    env: str
    n: int
    seed: int
    tool: str = "random"
    hard: bool = False


@dataclass(frozen=True)
class GenerateConfig:
    """How ``generate`` plans: the expert planner, ``workers`` processes (default: one per CPU),
    ``shard_size`` tasks per resumable shard, the run's ``seed``, the ``backend`` (local processes or
    a Ray cluster) and the ``robot``."""

    planner: PlannerConfig = PlannerConfig()
    workers: int = field(default_factory=lambda: os.cpu_count() or 1)
    shard_size: int = 64
    seed: int = 0  # planning seeds are (seed, task index)
    backend: str = "local"  # or "ray"
    robot: str = "panda"  # a name of elmp robots, or a robot description file


@dataclass
class Summary:
    done: int = 0
    succeeded: int = 0
    rejected: Counter = field(default_factory=Counter)
    skipped: int = 0  # already on disk when the run started
    wall_s: float = 0.0

    @property
    def per_hour(self) -> float:
        return 3600.0 * self.succeeded / self.wall_s if self.wall_s > 0 else 0.0


# ----------------------------------------------------------------------------- worker side


def plan_seed(cfg: GenerateConfig, index: int) -> int:
    """Task ``index``'s planning seed (:func:`elmp.planning.base.task_seed` of the run seed)."""
    from elmp.planning.base import task_seed

    return task_seed(cfg.seed, index)


def _task_problem(task, sampler_box):
    kind, payload = task[1], task[2]
    if kind == "problem":
        from elmp.types import Problem

        return Problem.from_dict(payload)
    from elmp.problems.sampling import ProblemSampler, sample_problem_at

    if sampler_box[0] is None:
        sampler_box[0] = ProblemSampler()
    spec = SampleSpec(**payload["spec"])
    return sample_problem_at(spec.env, spec.seed, payload["i"], spec.tool, spec.hard, sampler_box[0])


def _rounded(obj, digits: int = 7):
    """Floats rounded to 0.1 µm / 0.1 µrad: the stored problem compresses to about half."""
    if isinstance(obj, float):
        return round(obj, digits)
    if isinstance(obj, dict):
        return {k: _rounded(v, digits) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_rounded(v, digits) for v in obj]
    return obj


def run_task(task, cfg: GenerateConfig, sampler_box=None) -> dict:
    """Plan one task; returns a plain dict (picklable, backend-independent)."""
    from elmp.planning.ompl import plan_problem
    from elmp.robot.description import use_robot

    sampler_box = sampler_box if sampler_box is not None else [None]
    index = task[0]
    with use_robot(cfg.robot):  # (the sampler of a SampleSpec task is the robot's)
        problem = _task_problem(task, sampler_box)
        r = plan_problem(problem, cfg.planner, plan_seed(cfg, index))
    r["index"] = index
    r["problem_json"] = json.dumps(_rounded(problem.to_dict()), separators=(",", ":")) if r["success"] else ""
    return r


def _worker_main(tasks, results, cfg: GenerateConfig):
    import sys

    import torch

    torch.set_num_threads(1)
    box = [None]
    try:
        while True:
            task = tasks.get()
            if task is None:
                break
            try:
                results.put(run_task(task, cfg, box))
            except Exception as e:  # a bad task must not take the run down
                results.put(
                    {
                        "index": task[0],
                        "problem_id": "",
                        "success": False,
                        "reason": f"error:{type(e).__name__}:{e}"[:200],
                    }
                )
    finally:
        results.close()
        results.join_thread()  # the queue's feeder thread must hand over every result first
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(0)  # ompl 1.7.0 crashes at interpreter exit: never reach it


# ----------------------------------------------------------------------------- storage


def _parts_dir(out: str) -> str:
    return out + ".parts"


def _write_h5_atomic(path: str, rows: list[dict], rejects: list[dict], attrs: dict) -> None:
    import h5py

    from elmp.files import atomic_h5

    with atomic_h5(path) as f:
        for k, v in attrs.items():
            f.attrs[k] = v
        _write_rows(f, rows)
        g = f.create_group("rejected")
        g.create_dataset("index", data=np.array([r["index"] for r in rejects], dtype=np.int64))
        g.create_dataset(
            "problem_id", data=np.array([r["problem_id"] for r in rejects], dtype=object), dtype=h5py.string_dtype()
        )
        g.create_dataset(
            "reason", data=np.array([r["reason"] for r in rejects], dtype=object), dtype=h5py.string_dtype()
        )


def _write_rows(f, rows: list[dict]) -> None:
    import h5py

    n = len(rows)
    T, dof = rows[0]["trajectory"].shape if n else (0, 0)
    traj = np.stack([r["trajectory"] for r in rows]).astype(np.float32) if n else np.zeros((0, T, dof), np.float32)
    packed = {"compression": "gzip", "compression_opts": 6, "shuffle": True, "chunks": True} if n else {}
    f.create_dataset("trajectories", data=traj, **packed)
    f.create_dataset("index", data=np.array([r["index"] for r in rows], dtype=np.int64))
    str_t = h5py.string_dtype()
    for k in ("problem_id", "planner"):
        f.create_dataset(k, data=np.array([r[k] for r in rows], dtype=object), dtype=str_t)
    for k in ("dt", "plan_time_s", "total_time_s", "length", "raw_length"):
        f.create_dataset(k, data=np.array([r[k] for r in rows], dtype=np.float64))
    f.create_dataset("seed", data=np.array([r["seed"] for r in rows], dtype=np.int64))
    blobs = [r["problem_json"].encode("utf-8") for r in rows]
    offsets = np.concatenate([[0], np.cumsum([len(b) for b in blobs])]).astype(np.int64)
    buf = np.frombuffer(b"".join(blobs), dtype=np.uint8) if blobs else np.zeros(0, np.uint8)
    packed = {"compression": "gzip", "compression_opts": 9, "chunks": True} if len(buf) else {}
    f.create_dataset("problem_json", data=buf, **packed)
    f.create_dataset("problem_offsets", data=offsets)


def read_rows(path: str) -> tuple[list[dict], list[dict], dict]:
    """All rows (successes), rejections and attrs of an expert file or shard."""
    import h5py

    with h5py.File(path, "r") as f:
        n = len(f["index"])
        traj = f["trajectories"][:]
        buf = f["problem_json"][:].tobytes()
        off = f["problem_offsets"][:]
        cols = {k: f[k][:] for k in ("index", "dt", "plan_time_s", "total_time_s", "length", "raw_length", "seed")}
        strs = {k: [s.decode() if isinstance(s, bytes) else s for s in f[k][:]] for k in ("problem_id", "planner")}
        rows = [
            {
                **{k: (int(v[i]) if v.dtype.kind == "i" else float(v[i])) for k, v in cols.items()},
                **{k: v[i] for k, v in strs.items()},
                "trajectory": traj[i],
                "problem_json": buf[off[i] : off[i + 1]].decode("utf-8"),
            }
            for i in range(n)
        ]
        g = f["rejected"]
        rej = [
            {
                "index": int(i),
                "problem_id": p.decode() if isinstance(p, bytes) else p,
                "reason": r.decode() if isinstance(r, bytes) else r,
            }
            for i, p, r in zip(g["index"][:], g["problem_id"][:], g["reason"][:])
        ]
        attrs = dict(f.attrs)
    return rows, rej, attrs


def done_indices(out: str) -> set[int]:
    """Task numbers already on disk, in OUT and in its shards."""
    import h5py

    done: set[int] = set()
    for path in ([out] if os.path.exists(out) else []) + sorted(glob.glob(os.path.join(_parts_dir(out), "*.h5"))):
        with h5py.File(path, "r") as f:
            done.update(int(i) for i in f["index"][:])
            done.update(int(i) for i in f["rejected"]["index"][:])
    return done


def consolidate(out: str, attrs: dict) -> tuple[int, int]:
    """Merge OUT (if present) and every shard into OUT, atomically; remove the shards."""
    rows, rejects = [], []
    paths = ([out] if os.path.exists(out) else []) + sorted(glob.glob(os.path.join(_parts_dir(out), "*.h5")))
    for p in paths:
        r, j, _ = read_rows(p)
        rows += r
        rejects += j
    seen: set[int] = set()
    uniq = []
    for r in sorted(rows, key=lambda r: r["index"]):
        if r["index"] not in seen:
            seen.add(r["index"])
            uniq.append(r)
    rej = {r["index"]: r for r in rejects if r["index"] not in seen}
    _write_h5_atomic(out, uniq, sorted(rej.values(), key=lambda r: r["index"]), attrs)
    for p in paths:
        if p != out:
            os.remove(p)
    # a writer killed mid-shard leaves its temporary file (never a complete shard: shards appear
    # only by os.replace); the lock keeps any other writer out while this runs
    for p in glob.glob(os.path.join(_parts_dir(out), "*.tmp")):
        os.remove(p)
    if os.path.isdir(_parts_dir(out)):
        os.rmdir(_parts_dir(out))
    return len(uniq), len(rej)


@contextlib.contextmanager
def writer_lock(out: str):
    """Hold the exclusive writer lock of the dataset ``out`` (``<out>.lock``, a ``filelock`` lock,
    released when the holder exits, however it exits). A second writer is refused at once with an
    InputError naming ``--out``: two runs would plan the same tasks and race to consolidate."""
    from filelock import FileLock, Timeout

    path = os.path.abspath(out) + ".lock"
    os.makedirs(os.path.dirname(path), exist_ok=True)
    lock = FileLock(path, timeout=0, thread_local=False)
    try:
        lock.acquire()
    except Timeout:
        raise InputError(f"another process is writing {out} (it holds {path}); wait for it to finish, or give "
                         "another --out", "--out") from None  # fmt: skip
    try:
        yield
    finally:
        lock.release()


def merge_partial(out: str, cfg: GenerateConfig) -> tuple[int, int]:
    """Merge the shards of an unfinished run into OUT, so the data can be used now; a later run
    of the same command resumes from OUT (its task numbers count as done)."""
    out = os.path.abspath(out)
    attrs = {
        "format": FORMAT,
        "code_version": code_version(),
        "config": json.dumps(dataclasses.asdict(cfg), default=str),
        "source": "partial",
        "robot": cfg.robot,
    }
    if not os.path.exists(out) and not glob.glob(os.path.join(_parts_dir(out), "*.h5")):
        raise InputError("nothing to merge: no output file and no shards", "--out")
    import h5py

    for path in sorted(glob.glob(os.path.join(_parts_dir(out), "*.h5")))[:1] + ([out] if os.path.exists(out) else []):
        with h5py.File(path, "r") as f:  # keep the run's identity, so that it resumes only by the same command
            if "identity" in f.attrs:
                attrs["identity"] = f.attrs["identity"]
                break
    with writer_lock(out):
        return consolidate(out, attrs)


def merge_files(paths: list[str], out: str) -> tuple[int, int]:
    """Join the expert files ``paths`` into ``out`` (atomically; ``out`` may not be one of them).
    Task numbers are renumbered (file k's start after file k-1's largest), so ``limit`` subsets
    take the first files first; every file must have the same waypoints per trajectory."""
    robots: set[str] = set()
    if len(paths) < 2:
        raise InputError("give at least two expert files to merge", "paths")
    if os.path.abspath(out) in {os.path.abspath(p) for p in paths}:
        raise InputError(f"{out} is one of the inputs; write the merge to a new file", "--out")
    rows, rejects, configs, shape, base = [], [], [], None, 0
    for path in paths:
        if not os.path.isfile(path):
            raise InputError(f"{path} is not a file", "paths")
        try:
            r, j, attrs = read_rows(path)
        except (OSError, KeyError) as e:
            raise InputError(f"{path} is not an elmp expert file ({type(e).__name__}: {e})", "paths") from None
        if attrs.get("format") != FORMAT:
            raise InputError(f"{path} has format {attrs.get('format')!r}, expected {FORMAT!r}", "paths")
        for row in r:
            if shape is None:
                shape = row["trajectory"].shape
            elif row["trajectory"].shape != shape:
                raise InputError(f"{path} has trajectories of shape {row['trajectory'].shape}, the first file "
                                 f"{shape}", "paths")  # fmt: skip
        top = max([x["index"] for x in r] + [x["index"] for x in j], default=-1)
        rows += [{**x, "index": x["index"] + base} for x in r]
        rejects += [{**x, "index": x["index"] + base} for x in j]
        configs.append({"path": os.path.abspath(path), "config": attrs.get("config", ""), "offset": base})
        robot = attrs.get("robot", "panda")
        robots.add(robot.decode() if isinstance(robot, bytes) else str(robot))
        if len(robots) > 1:
            raise InputError(f"the files are of different robots ({', '.join(sorted(robots))})", "paths")
        base += top + 1
    attrs = {"format": FORMAT, "code_version": code_version(), "config": json.dumps({"merged": configs}),
             "source": "merged", "robot": next(iter(robots), "panda")}  # fmt: skip
    with writer_lock(out):
        _write_h5_atomic(out, rows, rejects, attrs)
    return len(rows), len(rejects)


# ----------------------------------------------------------------------------- driver


def _tasks_for(source) -> list[tuple]:
    from elmp.problems.io import ProblemSet

    if isinstance(source, SampleSpec):
        from elmp.problems.sampling import check_env

        check_env(source.env)
        if source.n <= 0:
            raise InputError(f"must be positive, got {source.n}", "n")
        spec = dataclasses.asdict(source)
        return [(i, "sample", {"spec": spec, "i": i}) for i in range(source.n)]
    problems = source.problems if isinstance(source, ProblemSet) else list(source)
    for p in problems:
        if p.goal_configuration is None:
            raise InputError("expert planning needs a goal_configuration", f"problem {p.id}")
    return [(i, "problem", p.to_dict()) for i, p in enumerate(problems)]


def _identity(source, cfg: GenerateConfig, tasks) -> dict:
    """What decides an expert file's content: the problems (a SampleSpec's arguments, or a digest
    of a problem set's tasks), the planner and its budget, the planning seed — not the workers,
    shard size or backend, which only decide how fast it is written."""
    import hashlib

    ident = {"planner": dataclasses.asdict(cfg.planner), "seed": int(cfg.seed)}
    if cfg.robot != "panda":  # (the files of the default robot keep the identity they had)
        ident["robot"] = cfg.robot
    if isinstance(source, SampleSpec):  # (not n: problem i does not depend on it, so --n may grow)
        ident["source"] = {k: v for k, v in dataclasses.asdict(source).items() if k != "n"}
    else:
        text = json.dumps([t[2] for t in tasks], sort_keys=True, default=str).encode()
        ident["source"] = {"problem_set_sha1": hashlib.sha1(text).hexdigest(), "n": len(tasks)}
    return json.loads(json.dumps(ident, default=str))


def _differences(old: dict, new: dict, prefix: str = "") -> list[str]:
    out = []
    for k in sorted(set(old) | set(new)):
        a, b = old.get(k), new.get(k)
        if isinstance(a, dict) and isinstance(b, dict):
            out += _differences(a, b, f"{prefix}{k}.")
        elif a != b:
            out.append(f"{prefix}{k}: {a!r} on disk, {b!r} now")
    return out


def _check_same_run(out: str, ident: dict) -> None:
    """Refuse to resume OUT (or its shards) written by a run with other arguments: its rows
    would be labelled with this run's attributes (InputError naming the differences)."""
    import h5py

    paths = ([out] if os.path.exists(out) else []) + sorted(glob.glob(os.path.join(_parts_dir(out), "*.h5")))
    for path in dict.fromkeys(paths[:1] + paths[-1:]):  # the first and the newest (once when they are one)
        with h5py.File(path, "r") as f:
            attrs = dict(f.attrs)
        old = attrs.get("identity")
        if old is not None:
            diff = _differences(json.loads(old), ident)
        else:  # files written before identities: compare what they recorded
            src = attrs.get("source")
            diff = []
            try:
                recorded = json.loads(src) if src not in (None, "problem-set", "partial") else None
            except (TypeError, ValueError):
                recorded = None
            if isinstance(recorded, dict) and "env" in ident["source"]:
                diff = _differences({"source": recorded}, {"source": ident["source"]})
            elif src in ("problem-set", None) and (src == "problem-set") != ("problem_set_sha1" in ident["source"]):
                diff = ["source: a problem set and sampled problems"]
        if diff:
            raise InputError(f"{out} was made with other arguments ({'; '.join(diff[:4])}): rerun with the same "
                             "arguments to resume it, or pass --force-new to start it over", "out")  # fmt: skip


def generate(
    source,
    out: str,
    cfg: GenerateConfig = GenerateConfig(),
    progress: bool = True,
    max_tasks: int | None = None,
    force_new: bool = False,
) -> Summary:
    """Plan every task of ``source`` (a ProblemSet, a list of Problems or a SampleSpec) not yet in
    ``out``; resumable — only by a run with the same problems, planner and seed (another is
    refused, naming the difference; ``force_new`` removes OUT and its shards first). ``max_tasks``
    stops after that many new tasks (tests, partial runs)."""
    if cfg.planner.planner not in PLANNERS:
        raise InputError(f"unknown planner {cfg.planner.planner!r}; known: {list(PLANNERS)}", "planner")
    if cfg.workers < 1:
        raise InputError(f"must be >= 1, got {cfg.workers}", "workers")
    if cfg.backend not in ("local", "ray"):
        raise InputError(f"unknown backend {cfg.backend!r}; use local or ray", "backend")
    theirs = getattr(source, "robot", None)  # a ProblemSet's robot is the run's
    if theirs is not None and theirs != cfg.robot:
        if cfg.robot != "panda":
            raise InputError(f"the problems are for robot {theirs!r}, the run for {cfg.robot!r}", "robot")
        cfg = dataclasses.replace(cfg, robot=theirs)
    tasks = _tasks_for(source)  # validates the source before anything is written
    out = os.path.abspath(out)
    ident = _identity(source, cfg, tasks)
    with writer_lock(out):
        if force_new:
            import shutil

            if os.path.exists(out):
                os.unlink(out)
            shutil.rmtree(_parts_dir(out), ignore_errors=True)
        else:
            _check_same_run(out, ident)
        return _generate(tasks, source, out, cfg, progress, max_tasks, ident)


def _generate(
    tasks, source, out: str, cfg: GenerateConfig, progress: bool, max_tasks: int | None, ident: dict
) -> Summary:
    os.makedirs(_parts_dir(out), exist_ok=True)
    done = done_indices(out)
    todo = [t for t in tasks if t[0] not in done]
    if max_tasks is not None:
        todo = todo[:max_tasks]
    attrs = {
        "format": FORMAT,
        "code_version": code_version(),
        "config": json.dumps(dataclasses.asdict(cfg), default=str),
        "source": json.dumps(dataclasses.asdict(source)) if isinstance(source, SampleSpec) else "problem-set",
        "identity": json.dumps(ident, sort_keys=True),
        "robot": cfg.robot,
    }
    summary = Summary(skipped=sum(1 for t in tasks if t[0] in done))
    t0 = time.perf_counter()
    runner = _run_ray if cfg.backend == "ray" else _run_local
    buf_rows: list[dict] = []
    buf_rej: list[dict] = []

    def flush():
        if buf_rows or buf_rej:
            name = f"shard-{int(time.time() * 1e3):013d}-{uuid.uuid4().hex[:6]}.h5"
            _write_h5_atomic(os.path.join(_parts_dir(out), name), buf_rows, buf_rej, attrs)
            buf_rows.clear()
            buf_rej.clear()

    bar = _Bar(len(todo), progress)
    try:
        for res in runner(todo, cfg):
            summary.done += 1
            if res["success"]:
                summary.succeeded += 1
                buf_rows.append(res)
            else:
                summary.rejected[res["reason"].split(":")[0]] += 1
                buf_rej.append(res)
            if len(buf_rows) + len(buf_rej) >= cfg.shard_size:
                flush()
            summary.wall_s = time.perf_counter() - t0
            bar.update(summary)
        flush()
    finally:
        bar.close()
    if len(done_indices(out)) >= len(tasks):
        consolidate(out, attrs)
    summary.wall_s = time.perf_counter() - t0
    return summary


class _Bar:
    def __init__(self, total: int, enabled: bool):
        self.enabled = enabled and total > 0
        if self.enabled:
            from elmp.progress import progress_bar

            self.p = progress_bar("expert data")
            self.p.start()
            self.t = self.p.add_task("plan", total=total, info="")

    def update(self, s: Summary):
        if self.enabled:
            info = f"{s.per_hour:,.0f} traj/h · success {s.succeeded / max(s.done, 1):.0%}"
            self.p.update(self.t, completed=s.done, info=info)

    def close(self):
        if self.enabled:
            self.p.stop()


def _run_local(todo, cfg: GenerateConfig):
    from elmp.planning.workers import spawn_map

    yield from spawn_map(_worker_main, (cfg,), todo, cfg.workers, "tasks")


def _run_ray(todo, cfg: GenerateConfig):
    try:
        import ray
    except ImportError as e:
        raise InputError("the ray backend needs the extra: pip install 'elmp[ray]'", "backend") from e
    if not todo:
        return
    started = not ray.is_initialized()
    if started:
        if os.environ.get("RAY_ADDRESS"):  # a running cluster (`ray start --head` / `ray up`)
            ray.init(address=os.environ["RAY_ADDRESS"], log_to_driver=False)
        else:  # a local instance with one CPU per worker
            ray.init(num_cpus=cfg.workers, include_dashboard=False, log_to_driver=False)
    try:
        remote = ray.remote(num_cpus=1, max_calls=0)(_ray_task)
        pending = [remote.remote(t, cfg) for t in todo]
        while pending:
            ready, pending = ray.wait(pending, num_returns=1)
            yield from ray.get(ready)
    finally:
        if started:
            ray.shutdown()


def _ray_task(task, cfg):
    return run_task(task, cfg)
