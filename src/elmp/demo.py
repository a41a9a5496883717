"""``elmp demo``: the shipped model on fresh problems of every scene family, checked and drawn.

With no arguments it loads the checkpoint inside the package (:mod:`elmp.checkpoints`), samples
``n_per_env`` problems (with random tools) in each scene family — the three training families
and the two unseen ones, Cabinet and Bin —, plans them one at a time (so the times are
per-problem) with the hybrid planner (the model proposes; ``planner="policy"``: the model alone,
in closed loop), judges every trajectory with the mesh collision checker (the evaluation
protocol's, independent of the sphere model the policy was trained with), prints a table with
each verified status and the stage that solved it, and writes a self-contained viewer page
(``elmp-demo.html``).

Problems come from the held-out seed range (:data:`DEMO_SEED` + family index, inside 9000–9999,
which training refuses), so the demo shows problems the model has never seen and is the same on
every machine.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

from elmp.errors import InputError
from elmp.protocol import MAX_STEPS

DEMO_SEED = 9900
FAMILIES = ("tabletop", "cubby", "dresser", "cabinet", "bin")


@dataclass
class DemoResult:
    """What :func:`run_demo` did: problems, trajectories, records (one per problem, in order),
    the metrics document, where the page went, and wall times (s) per stage."""

    problems: list
    trajectories: list
    records: list
    metrics: dict
    html: str | None
    checkpoint: str
    timing: dict = field(default_factory=dict)


def demo_problems(n_per_env: int = 2, envs=FAMILIES, seed: int = DEMO_SEED) -> list:
    """``n_per_env`` problems of each family in ``envs``, family k at seed ``seed + k`` of the
    held-out range, with random tools."""
    from elmp.problems.sampling import ProblemSampler, check_env, sample_problem_at
    from elmp.problems.seeds import HELDOUT

    if isinstance(n_per_env, bool) or not isinstance(n_per_env, int) or n_per_env < 1:
        raise InputError(f"expected an integer >= 1, got {n_per_env!r}", "n_per_env")
    envs = tuple(envs)
    if not envs:
        raise InputError("give at least one scene family", "envs")
    for e in envs:
        check_env(e)
    if not (seed in HELDOUT and seed + len(FAMILIES) - 1 in HELDOUT):
        raise InputError(f"demo seeds must lie in the held-out range {HELDOUT.start}-{HELDOUT.stop - 1}", "seed")
    sampler = ProblemSampler()
    return [
        sample_problem_at(e, seed + FAMILIES.index(e) if e in FAMILIES else seed, i, tool="random", sampler=sampler)
        for e in envs
        for i in range(n_per_env)
    ]


def run_demo(
    checkpoint: str | None = None,
    n_per_env: int = 2,
    envs=FAMILIES,
    html: str | None = "elmp-demo.html",
    max_steps: int = MAX_STEPS,
    seed: int = DEMO_SEED,
    threads: int | None = None,
    progress=None,
    planner: str = "hybrid",
) -> DemoResult:
    """Plan, check and draw the demo problems; see the module docstring.

    ``checkpoint``: a checkpoint path, default the shipped model. ``planner``: ``hybrid`` (the
    default: the model proposes, verification judges, RRTConnect finishes what it does not) or
    ``policy`` (the model alone, ``max_steps`` per rollout). ``html``: the page to write, None
    for none. ``progress(stage, done, total)`` as in :func:`elmp.evaluation.runner.evaluate`."""
    from elmp.checkpoints import default_checkpoint
    from elmp.evaluation.runner import evaluate, metrics_document
    from elmp.planning.registry import get_planner

    if planner not in ("hybrid", "policy"):
        raise InputError(f"the demo shows the learned planners: hybrid or policy, got {planner!r}", "planner")
    t0 = time.perf_counter()
    path = checkpoint or default_checkpoint()
    problems = demo_problems(n_per_env, envs, seed)
    t1 = time.perf_counter()
    opts = {"batch_size": 1, "max_steps": max_steps} if planner == "policy" else {}
    planner = get_planner(planner, checkpoint=path, threads=threads, **opts)
    t2 = time.perf_counter()
    ev = evaluate(problems, planner, seed=0, progress=progress)
    t3 = time.perf_counter()
    doc = metrics_document(ev, problems_path=None, seed=0)
    written = None
    if html:
        from elmp.viz.html import export_html

        title = f"elmp demo: {planner.name} on {len(problems)} held-out problems"
        written = str(export_html(problems, ev.trajectories, html, title=title))
    t4 = time.perf_counter()
    timing = {"sample_s": t1 - t0, "load_s": t2 - t1, "plan_and_check_s": t3 - t2, "html_s": t4 - t3,
              "total_s": t4 - t0, **ev.timing}  # fmt: skip
    return DemoResult(problems, ev.trajectories, ev.records, doc, written, path, timing)


def demo_table(result: DemoResult) -> str:
    """A plain-text table: one row per problem, then the totals."""
    head = f"{'problem':<24} {'tool':<12} {'status':<14} {'stage':<9} {'pos cm':>7} {'rot deg':>7} " \
           f"{'waypoints':>9} {'time s':>6}"  # fmt: skip
    rows = [head, "-" * len(head)]
    for p, t, r in zip(result.problems, result.trajectories, result.records):
        tool = "none" if p.tool is None else (p.tool.family or p.tool.name)
        pos = "-" if r.position_error_m is None else f"{100 * r.position_error_m:.1f}"
        rot = "-" if r.orientation_error_deg is None else f"{r.orientation_error_deg:.1f}"
        stage = t.stage or "-"
        rows.append(
            f"{p.id:<24} {tool[:12]:<12} {str(t.status or '?'):<14} {stage:<9} {pos:>7} {rot:>7} "
            f"{len(t.configurations):>9} {r.solution_time_s or 0:>6.2f}"
        )
    m = result.metrics
    rows.append("-" * len(head))
    rows.append(
        f"success {m['n_success']}/{m['n']} ({m['success_rate']:.0%}: reached within 1 cm and 15 deg, no collision "
        f"by the continuous check of the executed path); env collision {m['env_collision_rate']:.0%}, self collision "
        f"{m['self_collision_rate']:.0%}; mean solution time {m['solution_time_s']:.2f} s, cold start "
        f"{1000 * m['cold_start_time_s']:.0f} ms"
    )
    return "\n".join(rows)
