"""Planning from point clouds: points sampled on known primitives are the scene, every planner
plans from them, the cloud check verifies, and the primitives judge. Plus the checkers' cloud
paths against independent oracles (brute-force distances, the primitive scene)."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from elmp.geometry.cloud import PointCloud
from elmp.problems.sampling import sample_problems
from elmp.robot.mesh_checker import mesh_checker
from elmp.robot.sphere_checker import SphereChecker
from elmp.types import Scene
from elmp.verification.verify import verify


def cloud_of(problem, n=20_000, seed=0, radius=None):
    """The problem with its primitives replaced by n points sampled on their surfaces."""
    pts = problem.scene.sample_surface(n, np.random.default_rng(seed))
    return dataclasses.replace(problem, scene=Scene((), {}, PointCloud(pts, radius)))


@pytest.fixture(scope="module")
def problems():
    return sample_problems("tabletop", 2, seed=12) + sample_problems("cubby", 2, seed=11)


def test_sphere_checker_clearance_is_the_brute_force_sphere_distance(problems):
    p = cloud_of(problems[2], n=5000, radius=0.003)
    c = SphereChecker(p.scene, p.tool)
    rng = np.random.default_rng(0)
    sph = c.sph
    from elmp.robot.sphere_checker import _centres, _fk

    for q in rng.uniform(c.lower, c.upper, (50, 7)):
        frames = _fk(q, *c.kin)
        centres = _centres(frames, sph[0], sph[1])[c.n_static :]
        rad = sph[2][c.n_static :]
        d = np.linalg.norm(centres[:, None] - p.scene.cloud.points[None], axis=-1).min(1) - rad - 0.003
        assert c.clearances(q)[0] == pytest.approx(min(d.min(), 0.10), abs=1e-9)


def test_cloud_and_primitive_checkers_agree(problems):
    """Dense points on the primitives: the cloud is the primitive scene inflated by the point
    radius, less the gaps between points (a few mm at 20 k points)."""
    prim, cloud = problems[2], cloud_of(problems[2])
    a, b = SphereChecker(prim.scene, prim.tool), SphereChecker(cloud.scene, cloud.tool)
    qs = np.random.default_rng(1).uniform(a.lower, a.upper, (2000, 7))
    ea = np.array([a.clearances(q)[0] for q in qs])
    eb = np.array([b.clearances(q)[0] for q in qs])
    near = ea < 0.05
    assert near.sum() > 100
    diff = (eb - ea)[near]
    rho = cloud.scene.cloud.radius
    assert diff.min() >= -rho - 1e-9  # the cloud is never nearer than the surface by more than the radius
    assert np.median(np.abs(diff + rho)) < 0.005  # and otherwise off by the gaps between its points


def test_mesh_checker_sees_a_cloud_point_inside_a_link_or_the_tool(problems):
    p = problems[2]
    mc = mesh_checker()
    q = np.asarray(p.start)
    F = mc._link_frames(q[None])[0]
    hand = mc.links.index("panda_hand")
    inside = F[hand][:3, :3] @ mc.hull_centre[hand] + F[hand][:3, 3]  # the hand hull's centre
    far = np.array([[3.0, 3.0, 3.0]])
    for pts, expect, body in [(far, False, None), (np.vstack([far, inside]), True, "panda_hand")]:
        rep = mc.check(q, Scene((), {}, PointCloud(pts, radius=0.001)), p.tool)
        assert rep.env == expect
        if body:
            assert (body, -1) in rep.env_pairs
    if p.tool is not None:  # a point at the tool's first primitive's centre
        from elmp.robot.model import robot_model

        m = robot_model()
        import torch

        T = m.tcp(m.frames(torch.as_tensor(q[None], dtype=m.dtype))).numpy()[0]
        c = T[:3, :3] @ p.tool.primitives[0].center + T[:3, 3]
        rep = mc.check(q, Scene((), {}, PointCloud(c[None], radius=0.001)), p.tool)
        assert ("tool[0]", -1) in rep.env_pairs


@pytest.mark.parametrize("planner", ["rrtconnect", "hybrid"])
def test_planning_from_a_cloud_is_judged_free_by_the_primitives(problems, planner):
    import elmp

    clouds = [cloud_of(p) for p in problems]
    out = elmp.plan_many(clouds, planner, workers=1)
    n_ok = 0
    for prim, tr in zip(problems, out):
        assert tr.extras["verified_by"] == "point_cloud"
        assert len(tr.extras["time_from_start"]) == len(tr.configurations)
        if tr.extras["success"]:
            n_ok += 1
            judged, record = verify(prim, tr)
            assert not record.env_collision and not record.self_collision, (prim.id, record.collision)
            assert judged.extras["success"]
    assert n_ok >= 3, [t.extras["status"] for t in out]


def test_a_colliding_policy_path_on_a_cloud_names_the_cloud(problems):
    """Verification finds collisions with the cloud: a straight line through the cubby's shelves."""
    from elmp.robot.description import default_robot
    from elmp.types import Trajectory

    robot = default_robot()
    p = cloud_of(problems[2])
    end = np.clip(np.zeros(7), robot.lower + 0.01, robot.upper - 0.01)  # (a valid motion: inside the limits)
    tr = Trajectory(p.id, np.linspace(p.start, end, 40), 0.08, "test", extras={"has_trajectory": True})
    judged, record = verify(p, tr)
    assert record.env_collision and judged.extras["status"] == "env_collision"
    assert judged.extras["collision"]["pair"][1] == "point_cloud"
    assert not SphereChecker(p.scene, p.tool, env_margin=0.0).valid_many(tr.configurations).all()  # the planners agree


def test_plan_cli_scene_cloud(tmp_path, problems):
    from elmp.cli import main
    from elmp.problems.io import save_problems

    prim = problems[0]
    np.save(tmp_path / "cloud.npy", prim.scene.sample_surface(20_000, np.random.default_rng(0)))
    save_problems([prim], tmp_path / "p.json")
    rc = main(["plan", "--problems", str(tmp_path / "p.json"), "--scene-cloud", str(tmp_path / "cloud.npy"),
               "--planner", "rrtconnect", "--out", str(tmp_path / "t.json"), "--quiet"])  # fmt: skip
    t = json.loads((tmp_path / "t.json").read_text())
    assert rc in (0, 3) and t["verified_by"] == "point_cloud"
    # a bad cloud: exit 2, one line naming the file, nothing written
    (tmp_path / "bad.npy").write_bytes(b"nonsense")
    rc = main(["plan", "--problems", str(tmp_path / "p.json"), "--scene-cloud", str(tmp_path / "bad.npy"),
               "--planner", "rrtconnect", "--out", str(tmp_path / "t2.json"), "--quiet"])  # fmt: skip
    assert rc == 2 and not (tmp_path / "t2.json").exists()
