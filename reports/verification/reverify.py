"""Verify the results of a trajectory file again with the current verifier (after a change to it):
how many of the file's successes still are, and why not where not.

    python reports/verification/reverify.py PROBLEMS.json TRAJECTORIES.json

Paths the current verifier changed (split steps, limits) are audited again (pybullet, <= 0.005
rad per joint: :mod:`elmp.verification.audit`).
"""

from __future__ import annotations

import sys
import time
from collections import Counter


def main(problems_path: str, trajectories_path: str) -> int:
    import elmp
    from elmp.verification.verify import verify
    from elmp.viz.scene_data import load_trajectories

    ps = {p.id: p for p in elmp.load_problems(problems_path)}
    ts = [t for t in load_trajectories(trajectories_path) if t.extras.get("success")]
    from elmp.verification.audit import audit_path
    from elmp.verification.bullet import BulletWorld

    t0 = time.perf_counter()
    out = Counter()
    refined = colliding = 0
    world = BulletWorld()
    for t in ts:
        v, _ = verify(ps[t.problem_id], t)
        out[v.extras["status"]] += 1
        if len(v.configurations) != len(t.configurations):
            refined += 1
            if v.extras["success"] and audit_path(world, ps[t.problem_id], v.configurations).collides:
                colliding += 1
                print(f"  AUDIT: {t.problem_id} refined and verified, but the audit finds it colliding")
        if v.extras["status"] != "ok":
            print(
                f"  {t.problem_id}: {v.extras['status']} {v.extras.get('failure_reason') or v.extras.get('collision')}"
            )
    world.close()
    print(
        f"{trajectories_path}: {len(ts)} successes verified again: {dict(out)}; {refined} refined "
        f"(steps or limits), {colliding} of those colliding in the audit; {time.perf_counter() - t0:.0f} s"
    )
    return 0 if out.get("ok", 0) == len(ts) and not colliding else 1


if __name__ == "__main__":
    sys.exit(main(*sys.argv[1:]))
