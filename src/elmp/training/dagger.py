"""DAgger with the classical expert: the states a policy visits, relabelled by the planner.

Behaviour cloning only sees the expert's own states; in closed loop a small action error puts
the policy where the expert never was (the shipped model's typical failure: the tool walks into
the shelf it starts beside, a few waypoints in). DAgger (Ross et al., 2011) closes that gap:
roll the policy out on training problems, take the states it reached *before* it failed, and ask
the expert (RRTConnect, the same planner that made the data) for a path from each to the same
goal configuration. Those paths join the BC data.

The pipeline is three commands, each resumable on its own::

    elmp dagger-problems --checkpoint P.pt --data expert.h5 --n 2000 --out visited.json
    elmp generate-data --problems visited.json --out visited.h5
    elmp merge-data expert.h5 visited.h5 --out expert+visited.h5

This module holds the first step's logic (torch-free apart from the rollout it is given).
"""

from __future__ import annotations

import numpy as np

from elmp.errors import InputError
from elmp.types import PlanStatus, Problem, Trajectory

#: How many waypoints before the first collision a relabelled state is taken.
DEFAULT_BACK = (2, 5)


def check_back(back, field: str = "back") -> tuple[int, ...]:
    """``back`` as a tuple of ints >= 1 (waypoints before a collision; 0 would be the colliding
    state itself), else an InputError naming ``field``."""
    out = tuple(int(b) for b in back)
    if not out or min(out) < 1:
        raise InputError(f"must be >= 1 waypoints, got {list(back)}", field)
    return out


def visited_states(trajectory: Trajectory, rng: np.random.Generator, back=DEFAULT_BACK,
                   success_fraction: float = 0.25) -> list[int]:  # fmt: skip
    """Waypoint indices of a verified rollout (its :attr:`~elmp.types.Trajectory.result`) worth
    relabelling:

    - a collision first met at waypoint ``w``: the waypoints ``w - b`` for ``b`` in ``back`` (>= 1:
      the start itself is already in the data), the states from which the expert must steer away;
    - not reached (no collision): the middle and the last waypoint, where the policy hovers;
    - a success: with probability ``success_fraction`` one waypoint drawn from the first half
      (keeps the relabelled states from being only the hard ones).

    Indices are unique and sorted; empty when there is nothing to learn (or no path)."""
    result = trajectory.result
    n = len(trajectory.configurations)
    if not trajectory.planned or n < 3 or result is None:
        return []
    status = result.status
    if status in (PlanStatus.ENV_COLLISION, PlanStatus.SELF_COLLISION):
        w = int(result.collision["waypoint"])
        picks = [w - int(b) for b in back]
    elif status is PlanStatus.NOT_REACHED:
        picks = [n // 2, n - 1]
    elif status is PlanStatus.OK:
        picks = [int(rng.integers(1, max(2, n // 2)))] if rng.random() < success_fraction else []
    else:
        return []
    return sorted({i for i in picks if 1 <= i < n})


def relabel_problems(problems, trajectories, seed: int = 0, back=DEFAULT_BACK,
                     success_fraction: float = 0.25) -> list[Problem]:  # fmt: skip
    """One new problem per visited state of each verified rollout (:func:`visited_states`): the
    same scene, tool, target and goal configuration, starting where the policy was. Ids are
    ``<problem id>~w<waypoint>``. States outside the joint limits are dropped (the clamp keeps
    rollouts inside, so this only guards hand-made inputs); whether a state is collision-free is
    the expert's to judge (``generate-data`` rejects an invalid start as ``start_invalid``)."""
    back = check_back(back)
    rng = np.random.default_rng(seed)
    out = []
    for p, t in zip(problems, trajectories, strict=True):
        if p.goal_configuration is None:
            raise InputError(f"problem {p.id} has no goal_configuration (the expert plans to it; solve "
                             "the goals first, as generate-data's problems do)", "goal_configuration")  # fmt: skip
        Q = np.asarray(t.configurations, dtype=np.float64)
        for w in visited_states(t, rng, back, success_fraction):
            q = Q[w]
            d = p.to_dict()
            d["id"] = f"{p.id}~w{w}"
            d["start"] = [float(x) for x in q]
            try:
                out.append(Problem.from_dict(d))
            except InputError:  # outside the joint limits: nothing to relabel
                continue
    return out


def expert_problems(path: str, n: int | None, seed: int = 0) -> list[Problem]:
    """``n`` problems drawn without replacement (seeded) from an expert file's solved tasks (all
    of them when ``n`` is None), with their goal configurations."""
    import json

    import h5py

    try:
        f = h5py.File(path, "r")
    except OSError:
        raise InputError(f"{path} is not a readable HDF5 expert file", "data") from None
    with f:
        if "problem_json" not in f:
            raise InputError(f"{path} holds no problems (not an elmp expert file)", "data")
        buf = f["problem_json"][:].tobytes()
        off = f["problem_offsets"][:]
    k = len(off) - 1
    if n is not None and n < 1:
        raise InputError(f"must be >= 1, got {n}", "n")
    rows = np.arange(k) if n is None or n >= k else np.sort(np.random.default_rng(seed).choice(k, n, replace=False))
    return [Problem.from_dict(json.loads(buf[off[i] : off[i + 1]].decode("utf-8"))) for i in rows]


__all__ = ["DEFAULT_BACK", "check_back", "expert_problems", "relabel_problems", "visited_states"]
