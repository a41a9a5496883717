"""Run a planner on a problem set and judge every trajectory by the same independent checker.

:func:`evaluate` plans all problems with a :class:`~elmp.planning.base.Planner`, then
scores each trajectory with :func:`elmp.verification.record.evaluate_configurations` (mesh-based
continuous collision check of robot + tool over the executed path, goal errors, SPARC, path lengths) —
the planner's own verdict (``extras["success"]``) plays no part in the score, except that a
run flagged ``has_trajectory = False`` (a global planner that found nothing) is scored as a run
without a trajectory. It measures throughput: planning, checking and end-to-end problems/s (the
checking stage runs with one torch thread by default and after one untimed warm-up record).

:func:`metrics_document` turns an :class:`Evaluation` into the metrics file of
``docs/formats.md`` (every interface key, overall and under ``"by_env"``) plus extras: ``format``,
``planner``, ``planner_kind``, ``planner_config``, ``problems``, ``seed``, ``throughput``,
``by_hardness`` (``"standard"`` / ``"hard"`` groups, for Table III), ``planner_reasons`` (the
planners' own outcome counts), ``statuses`` (the verified statuses), ``stages`` (hybrid: what
each stage solved and how fast), ``heldout_fraction`` (share of problems whose ids carry a
held-out seed) and ``n_training_seed_problems`` (sampled problems whose seed is *not* held out;
imported problems carry no seed and count in neither).

:func:`evaluate_resumable` is :func:`evaluate` in chunks with a journal: each finished chunk's
records and verified trajectories are appended (flushed, fsynced) to a JSONL file, and a rerun of
the same evaluation plans only the problems the journal lacks — a killed evaluation of hundreds
of problems loses at most one chunk. ``elmp evaluate`` keeps its journal beside ``--json`` and
removes it once every output is written.
"""

from __future__ import annotations

import json
import time
from collections import Counter
from dataclasses import dataclass, field

import numpy as np

from elmp.errors import InputError
from elmp.evaluation.metrics import METRIC_KEYS, aggregate
from elmp.files import atomic_write_text
from elmp.types import Trajectory
from elmp.verification.record import TrajectoryRecord, evaluate_configurations

METRICS_FORMAT = "elmp.metrics/1"


@dataclass
class Evaluation:
    """The outcome of :func:`evaluate`; unpacks as ``records, trajectories = evaluate(...)``.

    Attributes
    ----------
    records : list of TrajectoryRecord
        One per problem, in order.
    trajectories : list of Trajectory
        One per problem, in order, as the planner returned them.
    planner : str
    planner_kind : str
        ``"global"`` or ``"reactive"``.
    planner_config : dict
    timing : dict
        ``plan_wall_s``, ``check_wall_s``, ``wall_s`` (s) and ``problems_per_s`` (end to end),
        ``planning_problems_per_s``, ``checking_problems_per_s``, ``workers``.
    """

    records: list[TrajectoryRecord]
    trajectories: list[Trajectory]
    planner: str = ""
    planner_kind: str = ""
    planner_config: dict = field(default_factory=dict)
    timing: dict = field(default_factory=dict)

    def __iter__(self):
        yield self.records
        yield self.trajectories


def record_for(problem, trajectory: Trajectory, checker=None) -> TrajectoryRecord:
    """Score one planner output (see the module docstring) -> TrajectoryRecord."""
    if trajectory.problem_id != problem.id:
        raise InputError(
            f"trajectory is for problem {trajectory.problem_id!r}, not {problem.id!r}", "trajectory.problem_id"
        )
    planned = trajectory.planned
    return evaluate_configurations(
        problem,
        trajectory.configurations if planned else None,
        dt=trajectory.dt,
        solution_time_s=trajectory.planning_time_s,
        cold_start_time_s=trajectory.first_action_time_s,
        planner=trajectory.planner,
        checker=checker,
    )


def _rate(n: int, s: float) -> float | None:
    return n / s if s > 0 else None


def evaluate(
    problems,
    planner,
    seed: int = 0,
    workers: int | None = None,
    checker=None,
    progress=None,
    indices=None,
    check_threads: int | None = 1,
) -> Evaluation:
    """Plan every problem with ``planner`` and judge every trajectory by the mesh checker.

    Parameters
    ----------
    problems : sequence of Problem or ProblemSet
    planner : Planner or str
        A :class:`~elmp.planning.base.Planner`, or a name / checkpoint path for
        :func:`~elmp.planning.registry.get_planner`.
    seed : int
        Run seed (problem i is planned with ``task_seed(seed, i)``).
    workers : int, optional
        Planner worker processes (classical planners); None: the planner's default.
    checker : MeshCollisionChecker, optional
        Default: the shared mesh checker.
    progress : callable, optional
        ``progress(stage, done, total)`` with stage ``"plan"`` or ``"check"``.
    indices : sequence of int, optional
        The problems' positions in their file (seeds); default 0 … n−1.
    check_threads : int, optional
        torch threads of the checking stage (default 1; None: leave the process's setting). Its
        tensors are small (FK of ~150 configurations per trajectory), so more threads only spin:
        on a 2-core machine shared with a training job, 2 threads made the stage ~8x slower.

    Returns
    -------
    Evaluation
    """
    from elmp.planning.base import Planner, as_problems
    from elmp.planning.registry import get_planner

    if check_threads is not None and (
        isinstance(check_threads, bool) or not isinstance(check_threads, int) or check_threads < 1
    ):
        raise InputError(f"expected an integer >= 1 or None, got {check_threads!r}", "check_threads")
    problems = as_problems(problems)
    if not problems:
        raise InputError("no problems to evaluate", "problems")
    if not isinstance(planner, Planner):
        planner = get_planner(planner)
    n = len(problems)

    def tick(stage):
        return None if progress is None else (lambda done: progress(stage, done, n))

    t0 = time.perf_counter()
    trajectories = planner.plan_many(problems, seed=seed, workers=workers, progress=tick("plan"), indices=indices)
    t_plan = time.perf_counter() - t0
    if len(trajectories) != n:  # pragma: no cover - a planner bug, not bad input
        raise RuntimeError(f"{planner.name} returned {len(trajectories)} trajectories for {n} problems")
    if checker is None:  # load the meshes before the checking clock starts
        from elmp.robot.mesh_checker import mesh_checker

        checker = mesh_checker()
    from elmp.runtime import torch_threads
    from elmp.verification.verify import bounded

    trajectories = [bounded(t) for t in trajectories]  # as verify does: no step longer than the bound
    with torch_threads(check_threads):
        record_for(problems[0], trajectories[0], checker)  # warm-up (lazily built kinematics), not timed
        t1 = time.perf_counter()
        records = []
        for k, (p, tr) in enumerate(zip(problems, trajectories)):
            records.append(record_for(p, tr, checker))
            if progress is not None:
                progress("check", k + 1, n)
        t_check = time.perf_counter() - t1
        from elmp.verification.verify import with_verdict

        # each trajectory carries the verdict of its record: plan and evaluate never disagree
        trajectories = [with_verdict(p, tr, r) for p, tr, r in zip(problems, trajectories, records)]
    timing = {
        "n": n,
        "plan_wall_s": t_plan,
        "check_wall_s": t_check,
        "wall_s": t_plan + t_check,
        "problems_per_s": _rate(n, t_plan + t_check),
        "planning_problems_per_s": _rate(n, t_plan),
        "checking_problems_per_s": _rate(n, t_check),
        "workers": workers if workers is not None else getattr(planner, "workers", 1),
        "batch_size": getattr(planner, "batch_size", None),
    }
    return Evaluation(records, trajectories, planner.name, planner.kind, planner.config(), timing)


JOURNAL_FORMAT = "elmp.evaluation-journal/1"


def journal_path(json_path: str) -> str:
    """Where ``elmp evaluate --json PATH`` journals its progress."""
    return str(json_path) + ".partial.jsonl"


def _journal_header(planner, problems, seed: int) -> dict:
    from elmp.verification.verify import VERIFIER

    # the verifier too: a journal of an older check is never resumed into today's verdicts
    return {"format": JOURNAL_FORMAT, "planner": planner.name, "planner_config": json.loads(dumps(planner.config())),
            "seed": int(seed), "problems": [p.id for p in problems], "verifier": VERIFIER}  # fmt: skip


def _read_journal(path: str, header: dict) -> tuple[dict, int]:
    """-> ({problem id: (record, trajectory)}, byte length of its complete lines). Entries are
    appended as whole lines, so only a fragment after the last newline (a write cut short by a
    kill) can be incomplete: it is ignored (and truncated away). A journal of another evaluation
    is refused."""
    with open(path, "rb") as f:
        data = f.read()
    complete = data[: data.rfind(b"\n") + 1]
    done: dict = {}
    for n, raw in enumerate(complete.splitlines()):
        try:
            d = json.loads(raw)
        except (json.JSONDecodeError, UnicodeDecodeError):
            raise InputError(f"line {n + 1} is not JSON (remove the file, or pass --restart)", source=path) from None
        if n == 0:
            if d != header:
                raise InputError("holds a partial evaluation of another planner, configuration, seed or problem "
                                 "set; remove it (or pass --restart) to start over", source=path)  # fmt: skip
            continue
        try:
            rec = TrajectoryRecord.from_dict(d["record"], f"line {n + 1}.record")
            tr = Trajectory.from_dict(d["trajectory"], f"line {n + 1}.trajectory")
        except (KeyError, TypeError) as e:
            raise InputError(f"line {n + 1}: not a journal entry ({e})", source=path) from None
        done[rec.problem_id] = (rec, tr)
    return done, len(complete)


def evaluate_resumable(problems, planner, journal: str, seed: int = 0, workers: int | None = None, progress=None,
                       chunk: int = 32, restart: bool = False, **kw) -> Evaluation:  # fmt: skip
    """:func:`evaluate` in chunks of ``chunk`` problems, appending each chunk's records and
    verified trajectories to ``journal`` (JSONL: a header naming the planner, its configuration,
    the seed and the problem ids, then one entry per problem). Problems already in the journal are
    not planned again; ``restart`` discards it. Seeds are per problem index, so a resumed run
    plans each problem as an uninterrupted one would. The journal is left in place (the caller
    removes it once its outputs are written)."""
    import os

    from elmp.planning.base import Planner, as_problems
    from elmp.planning.registry import get_planner

    if isinstance(chunk, bool) or not isinstance(chunk, int) or chunk < 1:  # before any file is touched
        raise InputError(f"expected an integer >= 1, got {chunk!r}", "chunk")
    problems = as_problems(problems)
    if not problems:
        raise InputError("no problems to evaluate", "problems")
    if not isinstance(planner, Planner):
        planner = get_planner(planner)
    header = _journal_header(planner, problems, seed)
    done: dict = {}
    good = 0
    if os.path.exists(journal) and not restart:
        done, good = _read_journal(journal, header)
        with open(journal, "r+b") as f:  # drop a torn last line
            f.truncate(good)
    if not good:  # no journal (or not even its header): a new one
        with open(journal, "w", encoding="utf-8") as f:
            f.write(dumps(header, indent=None) + "\n")
            f.flush()
            os.fsync(f.fileno())
    todo = [i for i, p in enumerate(problems) if p.id not in done]
    n = len(problems)
    timing: dict = {}
    base = n - len(todo)
    for c in range(0, len(todo), chunk):
        idx = todo[c : c + chunk]
        off = base + c

        def tick(stage, k, total, off=off):
            if progress is not None:
                progress(stage, off + k, n)

        ev = evaluate([problems[i] for i in idx], planner, seed=seed, workers=workers, progress=tick, indices=idx, **kw)
        with open(journal, "a", encoding="utf-8") as f:
            for r, t in zip(ev.records, ev.trajectories):
                f.write(dumps({"record": r.to_dict(), "trajectory": t.to_dict()}, indent=None) + "\n")
                done[r.problem_id] = (r, t)
            f.flush()
            os.fsync(f.fileno())
        for k, v in ev.timing.items():
            if k.endswith("_s") or k == "n":
                timing[k] = timing.get(k, 0) + v
            else:
                timing.setdefault(k, v)
    records = [done[p.id][0] for p in problems]
    trajectories = [done[p.id][1] for p in problems]
    m = timing.get("n", 0)
    timing.update(n=m, resumed=n - len(todo))  # n: the problems planned in this run
    for k, num in (("problems_per_s", "wall_s"), ("planning_problems_per_s", "plan_wall_s"),
                   ("checking_problems_per_s", "check_wall_s")):  # fmt: skip
        timing[k] = _rate(m, timing.get(num, 0.0)) if m else None
    return Evaluation(records, trajectories, planner.name, planner.kind, planner.config(), timing)


def metrics_document(ev: Evaluation, problems_path: str | None = None, seed: int = 0) -> dict:
    """The metrics file of ``docs/formats.md`` for an evaluation (see the module docstring)."""
    doc = aggregate(ev.records, by_env=True)
    reasons = Counter(str(t.planner_reason or "unknown").split(":")[0]
                      for t in ev.trajectories)  # fmt: skip
    statuses = Counter(str(t.status or "unverified") for t in ev.trajectories)
    doc.update(
        format=METRICS_FORMAT,
        planner=ev.planner,
        planner_kind=ev.planner_kind,
        planner_config=ev.planner_config,
        problems=problems_path,
        seed=int(seed),
        throughput=ev.timing,
        by_hardness=_by_hardness(ev.records),
        planner_reasons=dict(reasons.most_common()),
        statuses=dict(statuses.most_common()),
        stages=_stages(ev.trajectories),
        **_provenance(ev.records),
    )
    return doc


def _stages(trajectories) -> dict | None:
    """For a planner with stages (hybrid): per stage the share of problems it solved and the
    median / p95 solution time of those problems; None for single-stage planners."""
    if not any("stage" in t.extras for t in trajectories):  # (a staged planner's results)
        return None
    n = len(trajectories)
    out = {}
    for name in sorted({str(t.stage) for t in trajectories}):
        ts = [t.planning_time_s for t in trajectories if str(t.stage) == name
              and t.planning_time_s is not None]  # fmt: skip
        k = sum(str(t.stage) == name for t in trajectories)
        out[name] = {"n": k, "share": k / n, "median_time_s": float(np.median(ts)) if ts else None,
                     "p95_time_s": float(np.percentile(ts, 95)) if ts else None}  # fmt: skip
    return out


def _by_hardness(records) -> dict:
    return {
        name: aggregate([r for r in records if r.hard == flag], by_env=False)
        for name, flag in (("standard", False), ("hard", True))
        if any(r.hard == flag for r in records)
    }


def _provenance(records) -> dict:
    from elmp.problems.seeds import is_heldout, seed_of

    return {
        "heldout_fraction": float(np.mean([is_heldout(r.problem_id) for r in records])),
        "n_training_seed_problems": sum(
            seed_of(r.problem_id) is not None and not is_heldout(r.problem_id) for r in records
        ),
    }


def subset_document(
    doc: dict, records, problem_ids, problems_path: str | None = None, source: str | None = None
) -> dict:
    """The metrics document of an evaluation re-scored on some of its problems, from its records.

    The same trajectories, not re-planned: ``doc`` is the full run's metrics document (its planner
    fields are kept), ``records`` its per-problem records (:func:`read_records`), ``problem_ids``
    the subset, in any order. Per-batch timing and planner reasons are dropped (they are not in
    the records); ``problems`` is ``problems_path`` (the subset's file) and ``rescored_from``
    ``source`` (the full run's metrics file). Raises InputError naming
    ``problem_ids`` when one of them has no record."""
    by_id = {r.problem_id: r for r in records}
    missing = [i for i in problem_ids if i not in by_id]
    if missing:
        raise InputError(f"{len(missing)} of them have no record, e.g. {missing[0]!r}", "problem_ids")
    sub = [by_id[i] for i in dict.fromkeys(problem_ids)]
    out = {k: doc[k] for k in ("planner", "planner_kind", "planner_config", "seed") if k in doc}
    out = {**aggregate(sub, by_env=True), "format": METRICS_FORMAT, **out, "problems": problems_path,
           "by_hardness": _by_hardness(sub), **_provenance(sub), "rescored_from": source}  # fmt: skip
    return out


def _json_default(o):
    """Numpy and containers as in problem files; anything else (e.g. a config object) as text."""
    from elmp.files import json_default

    try:
        return json_default(o)
    except TypeError:
        return str(o)


def dumps(obj, indent: int | None = 2, separators: tuple[str, str] | None = None) -> str:
    """JSON text of metrics / trajectories (numpy values converted; NaN and inf refused)."""
    return json.dumps(obj, indent=indent, separators=separators, default=_json_default, allow_nan=False,
                      ensure_ascii=False)  # fmt: skip


def write_metrics(path: str, doc: dict) -> None:
    """Write a metrics document atomically."""
    atomic_write_text(path, dumps(doc) + "\n")


def write_trajectories(path: str, trajectories: list[Trajectory]) -> None:
    """Write a trajectory file (``elmp.trajectory/1``): one object for one trajectory, a JSON list
    for several (read back with :func:`elmp.viz.scene_data.load_trajectories`)."""
    if not trajectories:
        raise InputError("no trajectories to write", "trajectories")
    head = ("format", "problem_id", "planner", "dt", "planning_time_s", "first_action_time_s")
    docs = []
    for t in trajectories:
        d = t.to_dict()
        docs.append({**{k: d[k] for k in head}, **{k: v for k, v in d.items() if k not in head}})
    atomic_write_text(path, dumps(docs[0] if len(docs) == 1 else docs, indent=None) + "\n")


def compact_line(d: dict) -> str:
    """One record as one compact JSON line (no spaces; numbers exact, so that the records rebuild
    their metrics file to the last digit)."""
    return dumps(d, indent=None, separators=(",", ":"))


def write_records(path: str, records: list[TrajectoryRecord]) -> None:
    """One :class:`TrajectoryRecord` dict per line (JSONL, compact: :func:`compact_line`);
    :func:`read_records` reads it back."""
    atomic_write_text(path, "".join(compact_line(r.to_dict()) + "\n" for r in records))


def read_records(path: str) -> list[TrajectoryRecord]:
    """Records written by :func:`write_records` (``aggregate`` of them rebuilds the metrics)."""
    from elmp.files import read_text

    out = []
    for n, line in enumerate(read_text(path, "records file").splitlines(), 1):
        if not line.strip():
            continue
        try:
            d = json.loads(line)
        except json.JSONDecodeError as e:
            raise InputError(f"not valid JSON: {e.msg}", f"line {n}", source=str(path)) from None
        try:
            out.append(TrajectoryRecord.from_dict(d, f"line {n}"))
        except (InputError, TypeError) as e:
            raise InputError(str(e), f"line {n}", source=str(path)) from None
    return out


def _pct(x) -> str:
    return "–" if x is None else f"{100 * x:.1f}"


def _sec(x) -> str:
    if x is None:
        return "–"
    return f"{1000 * x:.1f} ms" if x < 1 else f"{x:.2f} s"


def summary_table(doc: dict) -> str:
    """A short plain-text table of a metrics document: one row per environment and the total."""
    w = max([12] + [len(e) + 2 for e in doc.get("by_env", {})])
    head = (
        f"{'env':<{w}}{'n':>6}{'success':>9}{'env col':>9}{'self col':>9}{'smooth':>8}"
        f"{'sol. time':>11}{'cold start':>12}"
    )
    rows = [head, "-" * len(head)]

    def row(name, m):
        return (
            f"{name:<{w}}{m['n']:>6}{_pct(m['success_rate']):>9}{_pct(m['env_collision_rate']):>9}"
            f"{_pct(m['self_collision_rate']):>9}{_pct(m['smooth_rate']):>8}{_sec(m['solution_time_s']):>11}"
            f"{_sec(m['cold_start_time_s']):>12}"
        )

    for env, m in doc.get("by_env", {}).items():
        rows.append(row(env, m))
    rows.append(row("all", doc))
    tp = doc.get("throughput") or {}
    if tp.get("problems_per_s"):
        rows.append(
            f"{doc.get('planner', '')}: {tp['problems_per_s']:.3f} problems/s end to end "
            f"(planning {tp['planning_problems_per_s']:.3f}/s, checking {tp['checking_problems_per_s']:.3f}/s)"
        )
    return "\n".join(rows)


__all__ = [
    "METRICS_FORMAT",
    "METRIC_KEYS",
    "Evaluation",
    "dumps",
    "evaluate",
    "metrics_document",
    "read_records",
    "record_for",
    "summary_table",
    "write_metrics",
    "write_records",
    "write_trajectories",
]
