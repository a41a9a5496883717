"""The metrics file: per-run records (:mod:`elmp.verification.record`) aggregated over a run.

:func:`aggregate` produces exactly the keys of the metrics file in ``docs/formats.md`` at the top
level and per environment under ``"by_env"``, plus Wilson 95 % intervals under ``"ci95"``;
:func:`paired_comparison` tests two planners on the same problems (exact McNemar).
"""

from __future__ import annotations

import numpy as np

from elmp.errors import InputError
from elmp.protocol import DT, ORIENTATION_TOLERANCE_DEG, POSITION_TOLERANCE_M  # noqa: F401 (re-exported)
from elmp.verification.record import TrajectoryRecord

#: the metrics-file keys (docs/formats.md), in order
METRIC_KEYS = (
    "n",
    "success_rate",
    "env_collision_rate",
    "self_collision_rate",
    "smooth_rate",
    "position_within_1cm",
    "position_within_5cm",
    "orientation_within_5deg",
    "orientation_within_15deg",
    "orientation_within_30deg",
    "ee_path_length_m",
    "joint_path_length_rad",
    "solution_time_s",
    "cold_start_time_s",
)
RATE_KEYS = tuple(k for k in METRIC_KEYS if k.endswith("_rate") or "_within_" in k)


# --------------------------------------------------------------------------- aggregation
def wilson(k: int, n: int, confidence: float = 0.95) -> tuple[float, float]:
    """Wilson score interval (lo, hi) of a proportion k/n (scipy's
    ``binomtest(k, n).proportion_ci(method="wilson")``); for n = 0 the uninformative (0, 1)."""
    from scipy.stats import binomtest

    for name, v in (("k", k), ("n", n)):
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)):
            raise InputError(f"expected an integer, got {v!r}", name)
    if n < 0 or k < 0 or k > n:
        raise InputError(f"expected 0 <= k <= n, got k={k}, n={n}", "k")
    if not 0.0 < float(confidence) < 1.0:
        raise InputError(f"must be in (0, 1), got {confidence!r}", "confidence")
    if n == 0:
        return 0.0, 1.0
    ci = binomtest(int(k), int(n)).proportion_ci(confidence_level=float(confidence), method="wilson")
    return max(0.0, float(ci.low)), min(1.0, float(ci.high))


PAIRED_KEYS = ("success", "env_collision", "tool_collision", "self_collision", "smooth")


def paired_comparison(a, b, key: str = "success") -> dict:
    """Two planners' records on the same problems compared on one yes/no outcome ``key``.

    Rows are matched by ``problem_id``; only problems in both (and, for the rates other than
    success, with a trajectory in both) count. At a benchmark's size two rates a few points apart
    are within their Wilson intervals, but the same problems make the comparison paired: only
    the discordant problems carry information, and under "no difference" each of them is a fair
    coin. Returns ``{"key", "n", "a", "b", "only_a", "only_b", "p_value"}``: ``a`` / ``b`` the
    rates, ``only_a`` the problems where the outcome holds for ``a`` and not ``b``, and
    ``p_value`` the exact two-sided McNemar test (binomial on the discordant pairs; 1.0 when there
    are none)."""
    from scipy.stats import binomtest

    if key not in PAIRED_KEYS:
        raise InputError(f"expected one of {list(PAIRED_KEYS)}, got {key!r}", "key")
    ra, rb = ({r.problem_id: r for r in _as_records(x, w)} for x, w in ((a, "a"), (b, "b")))
    ids = [i for i in ra if i in rb and (key == "success" or (ra[i].has_trajectory and rb[i].has_trajectory))]
    if not ids:
        raise InputError("the two record sets share no problem_id", "records")
    va = np.array([bool(getattr(ra[i], key)) for i in ids])
    vb = np.array([bool(getattr(rb[i], key)) for i in ids])
    only_a, only_b = int((va & ~vb).sum()), int((vb & ~va).sum())
    p = binomtest(only_a, only_a + only_b).pvalue if only_a + only_b else 1.0
    return {"key": key, "n": len(ids), "a": float(va.mean()), "b": float(vb.mean()),
            "only_a": only_a, "only_b": only_b, "p_value": float(p)}  # fmt: skip


def _as_records(records, where: str) -> list[TrajectoryRecord]:
    return [
        r if isinstance(r, TrajectoryRecord) else TrajectoryRecord.from_dict(r, f"{where}[{i}]")
        for i, r in enumerate(records)
    ]


def _mean(values) -> float | None:
    v = [float(x) for x in values if x is not None]
    return float(np.mean(v)) if v else None


def _group(recs: list[TrajectoryRecord]) -> dict:
    n = len(recs)
    planned = [r for r in recs if r.has_trajectory]
    m = len(planned)
    succ = [r for r in recs if r.success]
    counts = {
        "success_rate": (len(succ), n),
        "env_collision_rate": (sum(r.env_collision for r in planned), m),
        "self_collision_rate": (sum(r.self_collision for r in planned), m),
        "smooth_rate": (sum(r.smooth for r in planned), m),
        "position_within_1cm": (sum(r.position_error_m < 0.01 for r in planned), m),
        "position_within_5cm": (sum(r.position_error_m < 0.05 for r in planned), m),
        "orientation_within_5deg": (sum(r.orientation_error_deg < 5.0 for r in planned), m),
        "orientation_within_15deg": (sum(r.orientation_error_deg < 15.0 for r in planned), m),
        "orientation_within_30deg": (sum(r.orientation_error_deg < 30.0 for r in planned), m),
    }
    out: dict = {"n": n}
    for key in METRIC_KEYS[1:]:
        if key in counts:
            k, d = counts[key]
            out[key] = k / d if d else None
    out["ee_path_length_m"] = _mean(r.ee_path_length_m for r in succ)
    out["joint_path_length_rad"] = _mean(r.joint_path_length_rad for r in succ)
    out["solution_time_s"] = _mean(r.solution_time_s for r in recs)
    out["cold_start_time_s"] = _mean(r.cold_start_time_s for r in recs)
    times = [r.solution_time_s for r in recs if r.solution_time_s is not None]
    out["solution_time_median_s"] = float(np.median(times)) if times else None
    out["solution_time_p95_s"] = float(np.percentile(times, 95)) if times else None
    tool = (sum(r.tool_collision for r in planned), m)
    out["tool_collision_rate"] = tool[0] / m if m else None
    out["n_with_trajectory"] = m
    out["n_success"] = len(succ)
    counts["tool_collision_rate"] = tool
    out["ci95"] = {key: (list(wilson(k, d)) if d else None) for key, (k, d) in counts.items()}
    return out


def aggregate(records, by_env: bool = True) -> dict:
    """The metrics file of ``docs/formats.md`` from per-run records.

    Parameters
    ----------
    records : iterable of TrajectoryRecord or their dicts
    by_env : bool
        Also one object per environment under ``"by_env"`` (sorted by name).

    Returns
    -------
    dict
        Every key of :data:`METRIC_KEYS`: ``n``; rates as fractions in [0, 1] (success over all
        runs, the others over runs that produced a trajectory; None when there is none); path
        lengths as means over successful runs (None when none succeeded); times as means over
        the runs that report them. Extra keys: ``tool_collision_rate``, ``n_with_trajectory``,
        ``n_success`` and ``ci95`` = {rate key: [lo, hi] Wilson 95 % interval or None}.
    """
    recs = _as_records(records, "records")
    out = _group(recs)
    if by_env:
        envs = sorted({r.env for r in recs})
        out["by_env"] = {e: _group([r for r in recs if r.env == e]) for e in envs}
    return out
