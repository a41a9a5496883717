"""The held-out benchmark sets, made by one documented command with reserved seeds.

``elmp benchmark-sets --out DIR [--n-per-env 600] [--seed 9000]`` writes, with ``n`` = n-per-env
and base seed ``b`` (9000 by default):

============  ===================================  ==========  =====================
file          problems                             size        seeds (env: seed)
============  ===================================  ==========  =====================
heldout.json  tabletop, cubby, dresser, standard   3 n (1800)  b, b+1, b+2
hard.json     tabletop, cubby, dresser, hard       3 n (1800)  b+100, b+101, b+102
cabinet.json  cabinet (unseen family), standard    n (600)     b+200
bin.json      bin (unseen family), standard        n (600)     b+300
============  ===================================  ==========  =====================

Every problem has a random tool (``tool="random"``), id ``{env}-{seed}-{i:06d}`` and is problem i
of :func:`elmp.problems.sampling.sample_problem_at` (its RNG is seeded by (seed, i)), so a set is
the same on every machine and in any order or number of workers it is drawn. All seeds lie in
the held-out range 9000–9999 of :mod:`elmp.problems.seeds`, which training refuses
(:func:`elmp.problems.seeds.check_training_ids`); :func:`check_heldout` checks the opposite
direction when a benchmark file is loaded for evaluation. ``DIR/README.md`` and
``DIR/manifest.json`` record what was written.
"""

from __future__ import annotations

import concurrent.futures as cf
import json
import multiprocessing as mp
import os
from dataclasses import dataclass

from elmp.errors import InputError
from elmp.problems.seeds import HELDOUT, is_heldout, seed_of

DEFAULT_BASE_SEED = HELDOUT.start
DEFAULT_N_PER_ENV = 600


@dataclass(frozen=True)
class SetPart:
    """One family's share of a benchmark set: ``n_per_env`` problems of ``env`` at seed
    ``base + offset``."""

    env: str
    offset: int
    hard: bool = False
    tool: str = "random"


#: set name -> its parts; the file is ``{name}.json``
SETS: dict[str, tuple[SetPart, ...]] = {
    "heldout": (SetPart("tabletop", 0), SetPart("cubby", 1), SetPart("dresser", 2)),
    "hard": (SetPart("tabletop", 100, True), SetPart("cubby", 101, True), SetPart("dresser", 102, True)),
    "cabinet": (SetPart("cabinet", 200),),
    "bin": (SetPart("bin", 300),),
}
MAX_OFFSET = max(p.offset for parts in SETS.values() for p in parts)


def check_base_seed(base_seed: int) -> int:
    """The base seed must keep every set's seeds inside the held-out range."""
    if isinstance(base_seed, bool) or not isinstance(base_seed, int):
        raise InputError(f"expected an integer, got {base_seed!r}", "--seed")
    lo, hi = HELDOUT.start, HELDOUT.stop - 1 - MAX_OFFSET
    if not lo <= base_seed <= hi:
        raise InputError(
            f"must be in {lo}-{hi} so that every set's seeds (base … base+{MAX_OFFSET}) stay in the held-out "
            f"range {HELDOUT.start}-{HELDOUT.stop - 1}, got {base_seed}",
            "--seed",
        )
    return base_seed


def check_heldout(problems, what: str = "benchmark set") -> None:
    """Refuse sampled problems whose ids do not carry a held-out seed (imported external problems,
    whose ids carry no seed, are evaluation-only by convention and pass)."""
    bad = [p.id for p in problems if seed_of(p.id) is not None and not is_heldout(p.id)]
    if bad:
        raise InputError(
            f"{what} holds {len(bad)} problems from non-held-out seeds (e.g. {bad[0]!r}; benchmark seeds are "
            f"{HELDOUT.start}-{HELDOUT.stop - 1})",
            "problems",
        )


def _plan(names, n_per_env: int, base_seed: int) -> list[tuple[str, list[tuple[SetPart, int]]]]:
    unknown = [s for s in names if s not in SETS]
    if unknown:
        raise InputError(f"unknown set {unknown[0]!r}; known: {list(SETS)}", "--sets")
    return [(s, [(part, base_seed + part.offset) for part in SETS[s]]) for s in names]


# worker side: one sampler per process
_SAMPLER = None


def _init_worker():
    import torch

    torch.set_num_threads(1)


def _sample_task(task):
    global _SAMPLER
    from elmp.problems.sampling import ProblemSampler, sample_problem_at

    env, seed, i, tool, hard = task
    if _SAMPLER is None:
        _SAMPLER = ProblemSampler()
    return sample_problem_at(env, seed, i, tool, hard, _SAMPLER).to_dict()


def sample_tasks(tasks: list[tuple], workers: int = 1, progress=None) -> list:
    """Problems for tasks ``(env, seed, i, tool, hard)``, in order; ``workers > 1`` samples in spawn
    processes (the result is the same: each problem's RNG is seeded by (seed, i))."""
    from elmp.problems.sampling import ProblemSampler, sample_problem_at
    from elmp.types import Problem

    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise InputError(f"expected an integer >= 1, got {workers!r}", "--workers")
    out = []
    if workers == 1:
        sampler = ProblemSampler()
        for k, (env, seed, i, tool, hard) in enumerate(tasks):
            out.append(sample_problem_at(env, seed, i, tool, hard, sampler))
            if progress is not None:
                progress(k + 1)
        return out
    ctx = mp.get_context("spawn")
    with cf.ProcessPoolExecutor(workers, mp_context=ctx, initializer=_init_worker) as pool:
        for k, d in enumerate(pool.map(_sample_task, tasks, chunksize=4)):
            out.append(Problem.from_dict(d))
            if progress is not None:
                progress(k + 1)
    return out


def _readme(manifest: dict) -> str:
    n, b = manifest["n_per_env"], manifest["base_seed"]
    lines = [
        "# elmp held-out benchmark sets",
        "",
        f"Written by `{manifest['command']}` (elmp {manifest['elmp_version']}).",
        "",
        "Never train on these problems: their seeds lie in the reserved held-out range "
        f"{HELDOUT.start}–{HELDOUT.stop - 1} (`elmp.problems.seeds`), which `train-bc` / `finetune` refuse. "
        "Problem ids are `{env}-{seed}-{index:06d}`; problem i of (env, seed) is drawn from an RNG seeded by "
        "(seed, i), so the sets are identical on every machine.",
        "",
        "| file | problems | size | tools | env: seed |",
        "|---|---|---|---|---|",
    ]
    for s in manifest["sets"]:
        kinds = "hard" if all(p["hard"] for p in s["parts"]) else "standard"
        envs = ", ".join(p["env"] for p in s["parts"])
        seeds = ", ".join(f"{p['env']}: {p['seed']}" for p in s["parts"])
        tools = ", ".join(sorted({p["tool"] for p in s["parts"]}))
        lines.append(f"| `{s['file']}` | {envs} ({kinds}) | {s['n']} ({n} per env) | {tools} | {seeds} |")
    lines += [
        "",
        f"Base seed {b}; set offsets: heldout +0/+1/+2, hard +100/+101/+102, cabinet +200, bin +300.",
        "*Hard* problems place the tool / gripper −3 … +10 cm from the nearest obstacle at the target.",
        "",
        "Evaluate with e.g. `elmp evaluate --problems heldout.json --planner optimizer --json optimizer.json`.",
        "",
    ]
    return "\n".join(lines)


def write_benchmark_sets(
    out_dir: str,
    n_per_env: int = DEFAULT_N_PER_ENV,
    base_seed: int = DEFAULT_BASE_SEED,
    sets=None,
    workers: int = 1,
    progress=None,
    command: str | None = None,
) -> dict:
    """Sample the benchmark sets and write ``{name}.json``, ``README.md`` and ``manifest.json``.

    Parameters
    ----------
    out_dir : str
        Folder (created).
    n_per_env : int
        Problems per environment of each set (>= 1).
    base_seed : int
        See :func:`check_base_seed`.
    sets : sequence of str, optional
        Which of :data:`SETS` (default all, in that order).
    workers : int
        Sampling processes.
    progress : callable, optional
        ``progress(done, total)`` over all problems.
    command : str, optional
        The command line recorded in the README.

    Returns
    -------
    dict
        The manifest: ``n_per_env``, ``base_seed``, ``sets`` [{``name``, ``file``, ``n``,
        ``parts`` [{``env``, ``seed``, ``hard``, ``tool``, ``n``}]}].
    """
    from elmp import __version__
    from elmp.files import atomic_write_text
    from elmp.problems.io import ProblemSet, save_problems

    if isinstance(n_per_env, bool) or not isinstance(n_per_env, int) or n_per_env < 1:
        raise InputError(f"must be a positive integer, got {n_per_env!r}", "--n-per-env")
    base_seed = check_base_seed(base_seed)
    plan = _plan(list(SETS) if sets is None else list(sets), n_per_env, base_seed)
    tasks = [
        (part.env, seed, i, part.tool, part.hard) for _, parts in plan for part, seed in parts for i in range(n_per_env)
    ]
    total = len(tasks)
    problems = sample_tasks(tasks, workers, None if progress is None else (lambda k: progress(k, total)))
    os.makedirs(out_dir, exist_ok=True)
    manifest = {
        "format": "elmp.benchmark-sets/1",
        "n_per_env": n_per_env,
        "base_seed": base_seed,
        "elmp_version": __version__,
        "command": command or f"elmp benchmark-sets --out {out_dir} --n-per-env {n_per_env} --seed {base_seed}",
        "sets": [],
    }
    k = 0
    for name, parts in plan:
        chunk = problems[k : k + n_per_env * len(parts)]
        k += len(chunk)
        check_heldout(chunk, name)
        fname = f"{name}.json"
        save_problems(ProblemSet(chunk, extras={"benchmark_set": name}), os.path.join(out_dir, fname))
        manifest["sets"].append(
            {
                "name": name,
                "file": fname,
                "n": len(chunk),
                "parts": [{"env": p.env, "seed": s, "hard": p.hard, "tool": p.tool, "n": n_per_env} for p, s in parts],
            }
        )
    atomic_write_text(os.path.join(out_dir, "manifest.json"), json.dumps(manifest, indent=2) + "\n")
    atomic_write_text(os.path.join(out_dir, "README.md"), _readme(manifest))
    return manifest


__all__ = [
    "DEFAULT_BASE_SEED",
    "DEFAULT_N_PER_ENV",
    "SETS",
    "SetPart",
    "check_base_seed",
    "check_heldout",
    "sample_tasks",
    "write_benchmark_sets",
]
