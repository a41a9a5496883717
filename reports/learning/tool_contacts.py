"""Where the policy's paths collide, do the sphere models see it? For each problem of RECORDS whose
path collides, planned again (``--planner P``), the first colliding configuration on the executed
path (the mesh check, sampled finely around the verifier's first collision) and there the signed
distance of the robot's and the tool's spheres to the scene's exact SDF: a contact the spheres do
not see (all clear) is one the projection and the training objective cannot see either; and the
spheres' clearance at the two waypoints around it: both clear, the contact lies between waypoints,
where a projection of the waypoints does not look.

    python reports/learning/tool_contacts.py PROBLEMS.json RECORDS.jsonl CKPT [--planner policy] [--n 30]"""

import argparse
import json

import numpy as np


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("problems"), ap.add_argument("records"), ap.add_argument("checkpoint")
    ap.add_argument("--planner", default="policy")
    ap.add_argument("--n", type=int, default=30)
    a = ap.parse_args()
    import torch

    from elmp.geometry.sdf import pack_scenes
    from elmp.planning.registry import get_planner
    from elmp.problems.io import load_problems
    from elmp.robot.joint_path import JointPath  # noqa: F401  (the executed curves)
    from elmp.robot.model import pack_tool_spheres, robot_model
    from elmp.verification.collision import check_configurations, check_trajectory
    from elmp.verification.verify import prepared

    recs = {r["problem_id"]: r for r in map(json.loads, open(a.records))}
    ps = [p for p in load_problems(a.problems).problems if recs.get(p.id, {}).get("env_collision")][: a.n]
    model = robot_model(torch.float64)
    rows = []
    for p, t in zip(ps, get_planner(a.planner, a.checkpoint, batch_size=len(ps), threads=1).plan_many(ps)):
        q = np.asarray(prepared(p, t).configurations)
        c = check_trajectory(p, q, path_kind="linear")
        if c.env is False or c.first_env_index is None:
            continue
        i = int(c.first_env_index)
        seg = q[i] + np.linspace(0, 1, 41)[:, None] * (q[min(i + 1, len(q) - 1)] - q[i])
        env, _, _ = check_configurations(p, seg)
        hit = np.flatnonzero(env)
        if not len(hit):
            continue
        qc = seg[hit[0]][None]
        qt = torch.as_tensor(qc, dtype=torch.float64)
        d = model.env_distance(model.frames(qt), pack_scenes([p.scene], dtype=torch.float64),
                               pack_tool_spheres([p.tool], dtype=torch.float64))[0].numpy()  # fmt: skip
        M = model.num_robot_spheres
        arm, tool = d[:M], d[M:]
        tool = tool[tool < 1e3]
        ends = torch.as_tensor(q[[i, min(i + 1, len(q) - 1)]], dtype=torch.float64)  # the waypoints around it
        de = model.env_distance(model.frames(ends), pack_scenes([p.scene] * 2, dtype=torch.float64),
                                pack_tool_spheres([p.tool] * 2, dtype=torch.float64)).numpy()  # fmt: skip
        wp = [float(r[(r < 1e3)].min()) for r in de]
        step = float(np.abs(q[min(i + 1, len(q) - 1)] - q[i]).max())
        rows.append((p.id, i, len(q), float(arm.min()), float(tool.min()) if len(tool) else np.nan,
                     c.first_env_pair, wp))  # fmt: skip
        print(f"{p.id:24s} waypoint {i:3d}/{len(q):3d}  arm spheres min {arm.min():+.4f} m  tool spheres min "
              f"{rows[-1][4]:+.4f} m  (at waypoints {i}, {i + 1}: all spheres {wp[0]:+.4f}, {wp[1]:+.4f} m; "
              f"step {step:.3f} rad)  mesh pair {c.first_env_pair}")  # fmt: skip
    blind = sum(1 for r in rows if r[3] > 0 and (np.isnan(r[4]) or r[4] > 0))
    between = sum(1 for r in rows if min(r[6]) > 0)
    print(f"{len(rows)} colliding paths: at the first mesh contact the spheres see no penetration in {blind}; "
          f"both waypoints around it clear under the spheres in {between}")  # fmt: skip


if __name__ == "__main__":
    main()
