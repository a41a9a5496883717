"""Reports from metrics files: Markdown tables shaped like the paper's Tables I–III, and PNG plots.

``elmp report METRICS.json… --out DIR`` writes into DIR:

- ``report.md``:
  *Table I* (one row per method: env / self collision %, smooth %, position within 1 / 5 cm,
  orientation within 5 / 15 / 30°, EE and joint path length, plus n and success %);
  *Table II* (success % per environment, their average — the mean of the per-environment rates,
  as the paper's "Average Success" —, solution time and cold-start time);
  *Table III* (tool collision % and env collision % on standard vs hard problems, for every
  method whose inputs hold both, from the metrics files' ``by_hardness`` groups — one file with
  both kinds, or two files of one method: the same planner name, or the same label when labels
  are given, so two networks that share a planner name stay apart);
  per-environment breakdowns (a Table I per environment) and throughput (problems/s);
- ``success_by_env.png``, ``collisions.png``, ``times.png`` (log scale) and, with Table III,
  ``tool_collisions.png`` (matplotlib, Agg backend).

A method is named by its metrics file's ``planner`` (else the file name); give ``labels`` to
name them yourself. Two files of the same method with disjoint problem kinds (standard / hard)
make one Table III row; in Tables I and II every file is its own row.
"""

from __future__ import annotations

import json
import os

from elmp.errors import InputError
from elmp.evaluation.metrics import METRIC_KEYS

ENV_ORDER = ("tabletop", "cubby", "dresser", "cabinet", "bin")

TABLE_I = (
    ("Env. col. %", "env_collision_rate", "pct"),
    ("Self col. %", "self_collision_rate", "pct"),
    ("Smooth %", "smooth_rate", "pct"),
    ("Pos. 1 cm %", "position_within_1cm", "pct"),
    ("Pos. 5 cm %", "position_within_5cm", "pct"),
    ("Ori. 5° %", "orientation_within_5deg", "pct"),
    ("Ori. 15° %", "orientation_within_15deg", "pct"),
    ("Ori. 30° %", "orientation_within_30deg", "pct"),
    ("EE path (m)", "ee_path_length_m", "num"),
    ("Joint path (rad)", "joint_path_length_rad", "num"),
)


def load_metrics(path: str) -> dict:
    """Read and check a metrics file: every key of the metrics file (``docs/formats.md``) at the top level and in each
    ``by_env`` group (InputError naming the file and the missing field)."""
    from elmp.files import read_text

    text = read_text(path, "metrics file")
    try:
        d = json.loads(text)
    except json.JSONDecodeError as e:
        raise InputError(f"not valid JSON: {e.msg} at line {e.lineno}, column {e.colno}", source=str(path)) from None
    if not isinstance(d, dict):
        raise InputError(f"expected an object, got {type(d).__name__}", "<root>", str(path))
    groups = [("", d)] + [(f"by_env.{k}.", v) for k, v in (d.get("by_env") or {}).items()]
    for where, g in groups:
        if not isinstance(g, dict):
            raise InputError("expected an object", where.rstrip(".") or "<root>", str(path))
        for key in METRIC_KEYS:
            if key not in g:
                raise InputError("missing required field", f"{where}{key}", str(path))
    return d


def _pct(x) -> str:
    return "–" if x is None else f"{100 * x:.1f}"


def _num(x, digits: int = 2) -> str:
    return "–" if x is None else f"{x:.{digits}f}"


def _time(x) -> str:
    if x is None:
        return "–"
    if x < 0.1:
        return f"{1000 * x:.1f} ms"
    return f"{x:.2f} s"


def _cell(m: dict, key: str, fmt: str) -> str:
    v = m.get(key)
    return _pct(v) if fmt == "pct" else _num(v)


def _table(header: list[str], rows: list[list[str]]) -> str:
    align = ["---"] + ["---:"] * (len(header) - 1)
    out = ["| " + " | ".join(header) + " |", "| " + " | ".join(align) + " |"]
    out += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(out)


def _envs(docs: list[dict]) -> list[str]:
    seen = {e for d in docs for e in (d.get("by_env") or {})}
    return [e for e in ENV_ORDER if e in seen] + sorted(seen - set(ENV_ORDER))


def _labels(paths: list[str], docs: list[dict], labels) -> list[str]:
    if labels is not None:
        if len(labels) != len(paths):
            raise InputError(f"expected {len(paths)} labels (one per metrics file), got {len(labels)}", "--labels")
    stems = [os.path.splitext(os.path.basename(p))[0] for p in paths]
    if labels is not None:  # a label given to several files (one method's sets) names rows by file
        return [f"{n} [{s}]" if list(labels).count(n) > 1 else n for n, s in zip(labels, stems)]
    names = [d.get("planner") or os.path.splitext(os.path.basename(p))[0] for p, d in zip(paths, docs)]
    return [f"{n} [{s}]" if names.count(n) > 1 and n != s else n for n, s in zip(names, stems)]


def _ci(d: dict) -> str:
    """`` [lo–hi]``: the 95 % Wilson interval of the success rate in % (the metrics file's, else
    from its ``n`` and rate), or nothing."""
    from elmp.evaluation.metrics import wilson

    ci = (d.get("ci95") or {}).get("success")
    if not ci and d.get("n") and d.get("success_rate") is not None:
        ci = wilson(int(round(d["success_rate"] * d["n"])), int(d["n"]))
    return f" [{100 * ci[0]:.1f}–{100 * ci[1]:.1f}]" if ci else ""


def rows_i(labels, docs) -> tuple[list[str], list[list[str]]]:
    """Table I's header and rows: the MπNets metrics per method (n, success % with its 95 %
    interval)."""
    header = ["Method", "n", "Success % [95 % CI]"] + [h for h, _, _ in TABLE_I]
    rows = [
        [lab, str(d["n"]), _pct(d["success_rate"]) + _ci(d)] + [_cell(d, k, f) for _, k, f in TABLE_I]
        for lab, d in zip(labels, docs)
    ]
    return header, rows


def table_i(labels, docs) -> str:
    """Table I (Markdown): the MπNets metrics per method."""
    return _table(*rows_i(labels, docs))


def average_success(d: dict, envs: list[str]) -> float | None:
    """Mean of the per-environment success rates over ``envs`` present in ``d`` (the paper's
    "Average Success"); the overall rate when ``d`` has no per-environment groups."""
    by = d.get("by_env") or {}
    v = [by[e]["success_rate"] for e in envs if e in by and by[e]["success_rate"] is not None]
    if not by:
        return d.get("success_rate")
    return sum(v) / len(v) if v else None


def method_type(d: dict) -> str:
    """The paper's "Type" column: Sampling, Optimization, Local or Neural."""
    from elmp.planning.classical import OMPL_NAMES

    name, cfg = d.get("planner"), d.get("planner_config") or {}
    if name in OMPL_NAMES:
        return "Sampling"
    if name == "optimizer":
        return "Optimization"
    if name == "mpc":
        return "Local"
    if "network_kind" in cfg or "checkpoint" in cfg:
        return "Neural"
    return "–"


def rows_ii(labels, docs, envs) -> tuple[list[str], list[list[str]]]:
    """Table II's header and rows: success per environment, average success, the solution time's
    median, 95th percentile and mean, and the mean cold-start time."""
    header = (["Method", "Type"] + [f"{e.capitalize()} %" for e in envs]
              + ["Average %", "Sol. median", "Sol. p95", "Sol. mean", "CS mean"])  # fmt: skip
    rows = []
    for lab, d in zip(labels, docs):
        by = d.get("by_env") or {}
        cells = [_pct(by[e]["success_rate"]) if e in by else "–" for e in envs]
        rows.append(
            [lab, method_type(d)]
            + cells
            + [_pct(average_success(d, envs)), _time(d.get("solution_time_median_s")),
               _time(d.get("solution_time_p95_s")), _time(d["solution_time_s"]), _time(d["cold_start_time_s"])]
        )  # fmt: skip
    return header, rows


def table_ii(labels, docs, envs) -> str:
    """Table II (Markdown): success per environment and timing."""
    return _table(*rows_ii(labels, docs, envs))


_LATEX_SPECIAL = {"\\": r"\textbackslash{}", "%": r"\%", "&": r"\&", "_": r"\_", "#": r"\#", "$": r"\$",
                  "{": r"\{", "}": r"\}", "~": r"\textasciitilde{}", "^": r"\textasciicircum{}"}  # fmt: skip


def _tex(text: str) -> str:
    out = "".join(_LATEX_SPECIAL.get(c, c) for c in str(text))
    return out.replace("–", "--").replace("°", r"$^\circ$").replace("π", r"$\pi$")


def latex_table(header: list[str], rows: list[list[str]], caption: str, label: str) -> str:
    """A booktabs ``table`` of ``header`` and ``rows`` (text escaped for LaTeX)."""
    cols = "l" + "r" * (len(header) - 1)
    lines = [
        r"\begin{table}[t]",
        r"\centering",
        r"\small",
        rf"\caption{{{_tex(caption)}}}",
        rf"\label{{{label}}}",
        rf"\begin{{tabular}}{{{cols}}}",
        r"\toprule",
        " & ".join(_tex(h) for h in header) + r" \\",
        r"\midrule",
    ]
    lines += [" & ".join(_tex(c) for c in r) + r" \\" for r in rows]
    lines += [r"\bottomrule", r"\end{tabular}", r"\end{table}"]
    return "\n".join(lines) + "\n"


def hardness_groups(methods, docs) -> dict[str, dict[str, dict]]:
    """{method: {"standard": group, "hard": group}} merged over the inputs, one method name per
    metrics document (first file wins)."""
    out: dict[str, dict[str, dict]] = {}
    for method, d in zip(methods, docs):
        for kind, g in (d.get("by_hardness") or {}).items():
            out.setdefault(method, {}).setdefault(kind, g)
    return out


def table_iii(groups: dict) -> str | None:
    """Table III: tool and env collision % on standard vs hard problems; None if no method has both."""
    rows = []
    for method, g in groups.items():
        if "standard" in g and "hard" in g:
            s, h = g["standard"], g["hard"]
            rows.append(
                [
                    method,
                    _pct(s.get("tool_collision_rate")),
                    _pct(h.get("tool_collision_rate")),
                    _pct(s["env_collision_rate"]),
                    _pct(h["env_collision_rate"]),
                    str(s["n"]),
                    str(h["n"]),
                ]
            )
    if not rows:
        return None
    header = [
        "Method",
        "Tool col. % (standard)",
        "Tool col. % (hard)",
        "Env col. % (standard)",
        "Env col. % (hard)",
        "n standard",
        "n hard",
    ]
    return _table(header, rows)


def _throughput(labels, docs) -> str:
    rows = []
    for lab, d in zip(labels, docs):
        t = d.get("throughput") or {}

        def f(k, t=t):
            return "–" if t.get(k) is None else f"{t[k]:.3f}"

        rows.append(
            [
                lab,
                str(d["n"]),
                f("problems_per_s"),
                f("planning_problems_per_s"),
                f("checking_problems_per_s"),
                str(t.get("workers", "–")),
            ]
        )
    return _table(["Method", "n", "problems/s (end to end)", "planning /s", "checking /s", "workers"], rows)


def _plots(out_dir, labels, docs, envs, groups) -> list[str]:
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError as e:  # pragma: no cover - matplotlib is installed with elmp's viz/dev tools
        raise InputError(f"plots need matplotlib ({e}); pip install matplotlib", "matplotlib") from e
    import numpy as np

    from elmp.files import atomic_write

    written = []

    def bars(fname, title, ylabel, groups_x, series, log=False):
        fig, ax = plt.subplots(figsize=(max(6.0, 1.2 * len(groups_x) * max(1, len(series)) / 2) + 2.0, 4.0))
        x = np.arange(len(groups_x))
        w = 0.8 / max(1, len(series))
        for k, (name, vals, *ci) in enumerate(series):
            v = [np.nan if a is None else a for a in vals]
            err = None
            if ci and ci[0] is not None:  # 95 % intervals (lo, hi) per bar, as error bars
                # (clipped at 0: an interval computed over its own denominator may round a hair inside the rate)
                lo = [np.nan if c is None or a is None else max(0.0, a - c[0]) for a, c in zip(vals, ci[0])]
                hi = [np.nan if c is None or a is None else max(0.0, c[1] - a) for a, c in zip(vals, ci[0])]
                err = [lo, hi]
            bs = ax.bar(x + (k - (len(series) - 1) / 2) * w, v, w, label=name, yerr=err, capsize=3)
            ax.bar_label(bs, fmt="%.3g", fontsize=7, padding=2)
        ax.set_xticks(x, groups_x)
        ax.set_ylabel(ylabel)
        ax.set_title(title)
        if log:
            ax.set_yscale("log")
        ax.margins(y=0.12)  # room for the bar labels above the bars
        ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)  # beside, not over
        ax.grid(axis="y", alpha=0.3)
        fig.tight_layout()
        path = os.path.join(out_dir, fname)
        atomic_write(path, lambda f: fig.savefig(f, dpi=120, format="png"), binary=True)
        plt.close(fig)
        written.append(path)

    def pct(v):
        return None if v is None else 100 * v

    def ci(group, key):
        c = ((group or {}).get("ci95") or {}).get(key)
        return None if not c else (100 * c[0], 100 * c[1])

    cols = envs + ["average"]
    bars(
        "success_by_env.png",
        "Success rate per environment",
        "success (%)",
        cols,
        [
            (
                lab,
                [pct((d.get("by_env") or {}).get(e, {}).get("success_rate")) for e in envs]
                + [pct(average_success(d, envs))],
                [ci((d.get("by_env") or {}).get(e), "success_rate") for e in envs] + [None],
            )
            for lab, d in zip(labels, docs)
        ],
    )
    kinds = [("env", "env_collision_rate"), ("self", "self_collision_rate"), ("tool", "tool_collision_rate")]
    bars(
        "collisions.png",
        "Collision rates",
        "collision (%)",
        [k for k, _ in kinds],
        [
            (lab, [pct(d.get(key)) for _, key in kinds], [ci(d, key) for _, key in kinds])
            for lab, d in zip(labels, docs)
        ],  # fmt: skip
    )
    bars(
        "times.png",
        "Solution and cold-start time",
        "time (s, log scale)",
        ["solution median", "solution p95", "solution mean", "cold start mean"],
        [
            (
                lab,
                [
                    d.get("solution_time_median_s"),
                    d.get("solution_time_p95_s"),
                    d["solution_time_s"],
                    d["cold_start_time_s"],
                ],
            )
            for lab, d in zip(labels, docs)
        ],  # fmt: skip
        log=True,
    )
    both = {m: g for m, g in groups.items() if "standard" in g and "hard" in g}
    if both:
        bars(
            "tool_collisions.png",
            "Tool collision rate: standard vs hard problems",
            "tool collision (%)",
            ["standard", "hard"],
            [
                (m, [pct(g["standard"].get("tool_collision_rate")), pct(g["hard"].get("tool_collision_rate"))])
                for m, g in both.items()
            ],
        )
    return written


def comparability_warnings(names, docs) -> list[str]:
    """What makes rows of one table hard to compare: different problem counts or problem files
    (beside each other, a 3-problem run and a 300-problem one look alike)."""
    out = []
    ns = {n: d.get("n") for n, d in zip(names, docs)}
    if len(set(ns.values())) > 1:
        out.append("the inputs hold different numbers of problems (" + ", ".join(f"{k}: {v}" for k, v in ns.items())
                   + "): compare rates with their intervals (ci95 in the metrics files)")  # fmt: skip
    files = {d.get("problems") for d in docs if d.get("problems")}
    if len(files) > 1:
        out.append("the inputs were measured on different problem files (" + ", ".join(sorted(map(str, files))) + ")")
    return out


def write_report(paths, out_dir: str, labels=None, plots: bool = True) -> list[str]:
    """Write ``report.md`` (and the PNG plots) for metrics files ``paths`` into ``out_dir``.

    Parameters
    ----------
    paths : sequence of str
        Metrics files (``elmp evaluate --json``), one method each.
    out_dir : str
        Folder (created).
    labels : sequence of str, optional
        Row names, one per file; files with the same label are one method in Table III (give
        a method's standard and hard files the same label).
    plots : bool
        Also write the PNGs.

    Returns
    -------
    list of str
        The files written, ``report.md`` first.
    """
    from elmp.files import atomic_write_text

    paths = list(paths)
    if not paths:
        raise InputError("give at least one metrics file", "metrics")
    docs = [load_metrics(p) for p in paths]
    names = _labels(paths, docs, labels)
    envs = _envs(docs)
    # Table III's methods: the user's labels (they name methods), else the planner names
    methods = list(labels) if labels is not None else [d.get("planner") or n for n, d in zip(names, docs)]
    groups = hardness_groups(methods, docs)
    warns = comparability_warnings(names, docs)
    parts = [
        "# Evaluation report",
        "",
        *[f"> **Warning:** {w}" for w in warns],
        *([""] if warns else []),
        "Inputs: " + ", ".join(f"`{os.path.basename(p)}` ({n})" for p, n in zip(paths, names)) + ".",
        "Success = final position error < 1 cm, orientation error < 15° and no collision (env or self, tool "
        "included), mesh-checked over the whole executed path, continuously. Rates in %; collision, smoothness and "
        "accuracy rates over runs that produced a trajectory; path lengths over successful runs.",
        "",
        "## Table I — metrics (all problems)",
        "",
        table_i(names, docs),
        "",
        "## Table II — success per environment and timing",
        "",
        table_ii(names, docs, envs),
        "",
        "Average = mean of the per-environment success rates. Sol.: query → complete trajectory (median, 95th "
        "percentile, mean); CS (cold-start) mean: query → first action. `tables.tex`: Tables I and II in LaTeX.",
        "",
        "## Table III — tool-aware collisions, standard vs hard problems",
        "",
    ]
    t3 = table_iii(groups)
    parts += [t3 if t3 else "_Not available: no method has metrics of both standard and hard problems._", ""]
    parts += ["## Per-environment breakdown", ""]
    for e in envs:
        have = [(n, d["by_env"][e]) for n, d in zip(names, docs) if e in (d.get("by_env") or {})]
        parts += [f"### {e}", "", table_i([n for n, _ in have], [g for _, g in have]), ""]
    parts += ["## Throughput", "", _throughput(names, docs), ""]
    os.makedirs(out_dir, exist_ok=True)
    written = []
    if plots:
        pngs = _plots(out_dir, names, docs, envs, groups)
        parts += ["## Plots", ""] + [f"![{os.path.basename(p)}]({os.path.basename(p)})" for p in pngs] + [""]
        written += pngs
    md = os.path.join(out_dir, "report.md")
    tex = os.path.join(out_dir, "tables.tex")
    atomic_write_text(tex, "% elmp report: Tables I and II (\\usepackage{booktabs})\n"
                      + latex_table(*rows_i(names, docs), "Metrics on all problems (success with its 95 % interval)",
                                    "tab:elmp-metrics")
                      + latex_table(*rows_ii(names, docs, envs), "Success per environment and solution time",
                                    "tab:elmp-envs"))  # fmt: skip
    atomic_write_text(md, "\n".join(parts))
    return [md] + written + [tex]


__all__ = ["latex_table", "load_metrics", "rows_i", "rows_ii", "table_i", "table_ii", "table_iii", "write_report"]
