import numpy as np
import torch

from elmp.robot.spheres import load_link_mesh


def test_sphere_count_and_coverage(robot, model):
    sm = model.spheres
    assert sm.count <= 80
    assert set(sm.links) == set(robot.collision_links)
    import trimesh

    for name in sm.links:
        mesh = load_link_mesh(robot, name)
        pts = trimesh.sample.sample_surface(mesh, 20000, seed=777)[0]  # fresh samples, not the fit's
        s = sm.spheres_of(name)
        gap = (np.linalg.norm(pts[:, None] - s[None, :, :3], axis=-1) - s[None, :, 3]).min(axis=1)
        assert gap.max() <= 0.005, (name, gap.max())
        assert (s[:, 3] > 0).all() and (s[:, 3] < 0.12).all()


def test_self_pairs_are_non_adjacent_and_exclude_never_touching(robot, model):
    sm = model.spheres
    for a, b in sm.link_pairs:
        assert not robot.adjacent(a, b)
    assert ("panda_link1", "panda_link2") not in sm.link_pairs
    assert ("panda_hand", "panda_leftfinger") not in sm.link_pairs
    # base and forearm/hand can meet; the two fingers (8 cm apart, rigidly) never do
    assert ("panda_link0", "panda_hand") in sm.link_pairs
    assert ("panda_rightfinger", "panda_leftfinger") not in sm.link_pairs
    pair_links = {(sm.links[sm.link[i]], sm.links[sm.link[j]]) for i, j in sm.self_pairs}
    assert pair_links == set(sm.link_pairs)


def test_batched_self_distance_matches_brute_force(model, random_q):
    q = torch.as_tensor(random_q[:20])
    f = model.frames(q)
    d = model.self_distance(f)
    c = model.robot_sphere_centres(f).numpy()
    r = model.sphere_radii.numpy()
    for b in range(20):
        ref = [np.linalg.norm(c[b, i] - c[b, j]) - r[i] - r[j] for i, j in model.spheres.self_pairs]
        np.testing.assert_allclose(d[b].numpy(), ref, atol=1e-12)


def test_tool_never_checked_against_gripper_links(robot, model):
    hit = {model.spheres.links[model.spheres.link[i]] for i in model.tool_hit_spheres.tolist()}
    assert hit.isdisjoint(robot.tool_allowed_links)
    assert "panda_link0" in hit and "panda_link5" in hit


def test_sphere_model_is_conservative_against_mesh_checker(robot, model, checker, random_q):
    """Where the sphere model says 'free by 1 cm', the exact mesh checker must agree."""
    q = torch.as_tensor(random_q)
    f = model.frames(q)
    sphere_free = (model.self_distance(f).amin(1) > 0.01).numpy()
    mesh_self = np.array([r.self for r in checker.check_many(random_q)])
    assert sphere_free.sum() > 50
    assert not (sphere_free & mesh_self).any()
