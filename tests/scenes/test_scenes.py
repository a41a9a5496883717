"""Procedural scene families: determinism, validity, keep-out, round trip, and candidate poses.

Geometry facts are checked independently of the generators where possible: keep-out by
sampling the obstacles' volumes, pockets / drawers / bins by casting rays through the scene's
SDF from every candidate TCP position.
"""

from __future__ import annotations

import json
import math
import time
from functools import cache

import numpy as np
import pytest

from elmp.errors import InputError
from elmp.geometry.primitives import Box, Cylinder, Sphere
from elmp.scenes import (
    ENVIRONMENTS,
    TRAINING_ENVS,
    UNSEEN_ENVS,
    EnvironmentSample,
    Region,
    environment_from_seed,
    intersects_keepout,
    sample_environment,
)
from elmp.scenes.base import SceneSDF
from elmp.scenes.cubby import SEPARATORS
from elmp.types import Scene

FAMILIES = ("tabletop", "cubby", "dresser", "cabinet", "bin")
N_SEEDS = 50
KEEPOUT = np.array([0.22, 0.22, 0.5])


@cache
def samples(env: str) -> tuple[EnvironmentSample, ...]:
    return tuple(sample_environment(env, np.random.default_rng(seed)) for seed in range(N_SEEDS))


@cache
def candidates(env: str, kind: str) -> tuple[tuple[EnvironmentSample, np.ndarray], ...]:
    """(sample, poses (16,4,4)) for every seed that has such a sampler."""
    out = []
    for seed, es in enumerate(samples(env)):
        fn = es.sample_targets if kind == "targets" else es.sample_starts
        if fn is not None:
            out.append((es, fn(np.random.default_rng(1000 + seed), 16)))
    return tuple(out)


def _dump(scene: Scene) -> str:
    return json.dumps(scene.to_dict(), sort_keys=True)


def _volume_points(p, n: int, rng: np.random.Generator) -> np.ndarray:
    """Points filling the primitive's volume (plus its surface), in the world frame."""
    if isinstance(p, Box):
        local = rng.uniform(-1, 1, (n, 3)) * np.asarray(p.half_extents)
    elif isinstance(p, Cylinder):
        r = p.radius * np.sqrt(rng.uniform(0, 1, n))
        a = rng.uniform(0, 2 * np.pi, n)
        local = np.stack([r * np.cos(a), r * np.sin(a), rng.uniform(-p.height / 2, p.height / 2, n)], -1)
    else:
        v = rng.normal(size=(n, 3))
        local = p.radius * v / np.linalg.norm(v, axis=1, keepdims=True) * rng.uniform(0, 1, (n, 1)) ** (1 / 3)
    T = p.T
    inner = local @ T[:3, :3].T + T[:3, 3]
    return np.concatenate([inner, p.sample_surface(n, rng)])


def _in_keepout(points: np.ndarray) -> np.ndarray:
    return (np.abs(points[:, 0]) < KEEPOUT[0]) & (np.abs(points[:, 1]) < KEEPOUT[1]) & (points[:, 2] < KEEPOUT[2])


def _ray_distance(sdf, origins: np.ndarray, dirs: np.ndarray, max_dist: float) -> np.ndarray:
    """Sphere tracing: distance along each ray to the first obstacle surface (inf if none)."""
    t = np.zeros(len(origins))
    hit = np.zeros(len(origins), dtype=bool)
    for _ in range(400):
        active = ~hit & (t <= max_dist)
        if not active.any():
            break
        d = sdf(origins[active] + t[active, None] * dirs[active])
        idx = np.nonzero(active)[0]
        hit[idx[d < 1e-4]] = True
        t[idx] = np.where(d < 1e-4, t[idx], t[idx] + np.maximum(d, 1e-3))
    return np.where(hit, t, np.inf)


# ----------------------------------------------------------------------------- registry


def test_registry_names():
    assert TRAINING_ENVS == ("tabletop", "cubby", "dresser")
    assert UNSEEN_ENVS == ("cabinet", "bin")
    assert set(ENVIRONMENTS) == set(TRAINING_ENVS) | set(UNSEEN_ENVS)


def test_unknown_env_is_an_input_error():
    with pytest.raises(InputError) as e:
        sample_environment("kitchen", np.random.default_rng(0))
    assert e.value.field == "env"
    assert "kitchen" in str(e.value)
    for name in FAMILIES:
        assert name in str(e.value)
    with pytest.raises(InputError):
        environment_from_seed("kitchen", 0)


# ----------------------------------------------------------------------------- scenes


@pytest.mark.parametrize("env", FAMILIES)
def test_deterministic_per_seed_and_different_across_seeds(env):
    dumps = []
    for seed, es in enumerate(samples(env)):
        again = sample_environment(env, np.random.default_rng(seed))
        assert _dump(again.scene) == _dump(es.scene)
        T1 = es.sample_targets(np.random.default_rng(7), 8)
        T2 = again.sample_targets(np.random.default_rng(7), 8)
        np.testing.assert_array_equal(T1, T2)
        if es.sample_starts is not None:
            np.testing.assert_array_equal(
                es.sample_starts(np.random.default_rng(8), 4), again.sample_starts(np.random.default_rng(8), 4)
            )
        # the recorded seed rebuilds the scene
        rebuilt = environment_from_seed(env, es.scene.extras["seed"])
        assert _dump(rebuilt.scene) == _dump(es.scene)
        dumps.append(json.dumps([o.to_dict() for o in es.scene.obstacles]))
    assert len(set(dumps)) == len(dumps)
    # different target draws differ
    es = samples(env)[0]
    assert not np.allclose(
        es.sample_targets(np.random.default_rng(1), 8), es.sample_targets(np.random.default_rng(2), 8)
    )


@pytest.mark.parametrize("env", FAMILIES)
def test_primitives_valid_and_extras(env):
    for es in samples(env):
        assert isinstance(es, EnvironmentSample) and es.env == env
        sc = es.scene
        assert sc.extras["env"] == env
        assert isinstance(sc.extras["seed"], int) and isinstance(sc.extras["variant"], str)
        assert 1 <= len(sc.obstacles) <= 40
        for p in sc.obstacles:
            assert isinstance(p, (Box, Cylinder, Sphere))
            assert p.name
            assert all(isinstance(v, float) and math.isfinite(v) for v in p.center + p.quaternion)
            assert abs(np.linalg.norm(p.quaternion) - 1.0) < 1e-9
            if isinstance(p, Box):
                assert all(isinstance(v, float) and v > 0 for v in p.half_extents)
            elif isinstance(p, Cylinder):
                assert isinstance(p.radius, float) and p.radius > 0 and isinstance(p.height, float) and p.height > 0
            else:
                assert isinstance(p.radius, float) and p.radius > 0
            assert not p.is_padding


@pytest.mark.parametrize("env", FAMILIES)
def test_no_obstacle_in_robot_base_keepout(env):
    rng = np.random.default_rng(0)
    grid = np.stack(
        np.meshgrid(np.linspace(-0.219, 0.219, 12), np.linspace(-0.219, 0.219, 12), np.linspace(-0.05, 0.499, 12)),
        -1,
    ).reshape(-1, 3)
    for es in samples(env):
        for p in es.scene.obstacles:
            assert not intersects_keepout(p), (env, p.name)
            assert not _in_keepout(_volume_points(p, 400, rng)).any(), (env, p.name)
        assert (es.scene.sdf(grid) > 0).all()


def test_keepout_check_catches_intrusions():
    assert intersects_keepout(Box((0.3, 0.0, 0.2), (1, 0, 0, 0), (0.1, 0.1, 0.1)))
    assert not intersects_keepout(Box((0.35, 0.0, 0.2), (1, 0, 0, 0), (0.1, 0.1, 0.1)))
    assert intersects_keepout(Box((0.0, 0.0, 0.55), (1, 0, 0, 0), (0.1, 0.1, 0.1)))
    assert not intersects_keepout(Box((0.0, 0.0, 0.65), (1, 0, 0, 0), (0.1, 0.1, 0.1)))
    c45 = (math.cos(math.pi / 8), 0.0, 0.0, math.sin(math.pi / 8))
    assert intersects_keepout(Box((0.33, 0.33, 0.2), c45, (0.2, 0.01, 0.1)))  # corner-on
    assert intersects_keepout(Cylinder((0.3, 0.0, 0.2), (1, 0, 0, 0), 0.1, 0.2))
    assert not intersects_keepout(Sphere((0.35, 0.35, 0.2), (1, 0, 0, 0), 0.15))
    assert intersects_keepout(Sphere((0.3, 0.3, 0.2), (1, 0, 0, 0), 0.15))


@pytest.mark.parametrize("env", FAMILIES)
def test_scene_round_trips_through_json(env):
    for es in samples(env):
        d = json.loads(json.dumps(es.scene.to_dict()))
        back = Scene.from_dict(d)
        assert back.extras == es.scene.extras
        assert len(back.obstacles) == len(es.scene.obstacles)
        for a, b in zip(es.scene.obstacles, back.obstacles):
            assert type(a) is type(b) and a.name == b.name
            da, db = a.to_dict(), b.to_dict()
            assert da.keys() == db.keys()
            for k in da:
                if k in ("type", "name"):
                    assert da[k] == db[k]
                else:
                    np.testing.assert_allclose(da[k], db[k], atol=1e-12)


@pytest.mark.parametrize("env", FAMILIES)
def test_generation_is_fast(env):
    rng = np.random.default_rng(99)
    sample_environment(env, rng)
    t0 = time.perf_counter()
    for _ in range(20):
        sample_environment(env, rng)
    per_scene = (time.perf_counter() - t0) / 20
    assert per_scene < 0.025, f"{env}: {per_scene * 1e3:.1f} ms per scene"


# ----------------------------------------------------------------------------- candidate poses


def _check_poses(T: np.ndarray, n: int):
    assert T.shape == (n, 4, 4)
    assert np.isfinite(T).all()
    np.testing.assert_allclose(T[:, 3], np.tile([0, 0, 0, 1.0], (n, 1)), atol=0)
    R = T[:, :3, :3]
    np.testing.assert_allclose(R @ np.swapaxes(R, 1, 2), np.tile(np.eye(3), (n, 1, 1)), atol=1e-9)
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-9)


#: the smallest allowed TCP z · (0, 0, -1) per top-down family. Tabletop follows SPEC §2: roll
#: U(3π/4, 5π/4) and pitch U(±π/8) tilt the approach by up to acos(cos(π/8)·cos(π/4)) ≈ 49°.
DOWN_COS = {
    "tabletop": math.cos(math.pi / 8) * math.cos(math.pi / 4) - 1e-9,
    "dresser": math.cos(math.pi / 8 + 1e-6),
    "bin": math.cos(math.pi / 8 + 1e-6),
}


@pytest.mark.parametrize("kind", ["targets", "starts"])
@pytest.mark.parametrize("env", FAMILIES)
def test_candidate_poses_are_free_proper_and_oriented(env, kind):
    cands = candidates(env, kind)
    if kind == "starts" and env == "tabletop":
        assert cands == ()  # starts come from the neutral configuration
        return
    if kind == "starts":
        assert len(cands) > 0
    assert _start_sampler_matches_region(env, kind)
    for es, T in cands:
        _check_poses(T, 16)
        assert (es.scene.sdf(T[:, :3, 3]) > 0.01).all()
        z = T[:, :3, 2]
        if env in DOWN_COS:
            assert (-z[:, 2] >= DOWN_COS[env]).all()
        else:
            assert (np.abs(z[:, 2]) < 0.1).all()
    assert es.sample_targets(np.random.default_rng(0), 0).shape == (0, 4, 4)


def _start_sampler_matches_region(env, kind) -> bool:
    """start_region is recorded exactly when the family gives a start sampler."""
    if env == "tabletop":
        return True
    for es in samples(env):
        has = es.scene.extras.get("start_region") is not None
        if has != (es.sample_starts is not None):
            return False
    return True


def test_tabletop_targets_above_table_or_object_with_spec_orientation():
    for es, T in candidates("tabletop", "targets"):
        top = es.scene.extras["table_top"]
        objects = [o for o in es.scene.obstacles if o.name.startswith("object_")]
        p = T[:, :3, 3]
        heights = [np.full(len(p), top)]
        for o in objects:
            otop = o.center[2] + (o.half_extents[2] if isinstance(o, Box) else o.height / 2)
            flat = np.c_[p[:, :2], np.full(len(p), otop - 1e-3)]
            near = o.sdf(flat) <= 0.01 + 1e-3  # xy within 1 cm of the footprint
            heights.append(np.where(near, otop, np.nan))
        ok = np.zeros(len(p), dtype=bool)
        for h in heights:
            dz = p[:, 2] - h
            ok |= (dz >= 0.01 - 1e-9) & (dz <= 0.12 + 1e-9)
        assert ok.all()
        assert (np.hypot(p[:, 0], p[:, 1]) <= 0.8 + 1e-9).all()
        # on a task table (in xy)
        on = np.zeros(len(p), dtype=bool)
        for x0, x1, y0, y1 in es.scene.extras["task_tables"]:
            on |= (p[:, 0] >= x0) & (p[:, 0] <= x1) & (p[:, 1] >= y0) & (p[:, 1] <= y1)
        assert on.all()


def _local_axes(region: Region) -> np.ndarray:
    return region.frame.R.T  # rows: the region's x, y, z axes in the world frame


@pytest.mark.parametrize("kind", ["targets", "starts"])
@pytest.mark.parametrize("env", ["cubby", "cabinet"])
def test_pocket_candidates_inside_their_pocket(env, kind):
    for es, T in candidates(env, kind):
        region = Region.from_dict(es.scene.extras[f"{'goal' if kind == 'targets' else 'start'}_region"])
        p = T[:, :3, 3]
        assert region.contains(p, margin=0.04 - 1e-6).all()  # >= 4 cm from the pocket's faces
        sdf = SceneSDF(es.scene.obstacles)
        ax = _local_axes(region)
        # enclosed: walls behind (+x), left/right (±y), below/above (±z) ...
        for sign, a in [(1, 0), (1, 1), (-1, 1), (1, 2), (-1, 2)]:
            d = _ray_distance(sdf, p, np.tile(sign * ax[a], (len(p), 1)), 2.0)
            assert np.isfinite(d).all(), (env, sign, a)
        # ... and open towards the robot: the -x ray leaves through the open front
        half = region.half_extents[0]
        d = _ray_distance(sdf, p, np.tile(-ax[0], (len(p), 1)), 2 * half + 0.1)
        local = region.to_local(p)
        assert (d > local[:, 0] + half + 0.05).all()
        # the approach is horizontal, into the pocket (within 45° of its +x)
        z = T[:, :3, 2]
        assert (z @ ax[0] >= math.cos(math.pi / 4) - 1e-9).all()


@pytest.mark.parametrize("kind", ["targets", "starts"])
@pytest.mark.parametrize("env", ["dresser", "bin"])
def test_top_down_candidates_inside_their_container(env, kind):
    for es, T in candidates(env, kind):
        region = Region.from_dict(es.scene.extras[f"{'goal' if kind == 'targets' else 'start'}_region"])
        p = T[:, :3, 3]
        assert region.contains(p).all()
        sdf = SceneSDF(es.scene.obstacles)
        ax = _local_axes(region)
        local = region.to_local(p)
        # a floor (or an object on it) below, inside the container
        d = _ray_distance(sdf, p, np.tile([0, 0, -1.0], (len(p), 1)), 1.0)
        assert (d <= local[:, 2] + region.half_extents[2] + 0.01).all()
        # open above: nothing over the TCP for 0.3 m (e.g. no other drawer sticking out above)
        d = _ray_distance(sdf, p, np.tile([0, 0, 1.0], (len(p), 1)), 0.3)
        assert np.isinf(d).all(), env
        # walls around (drawer sides / front / back, tote walls or divider)
        for sign, a in [(1, 0), (-1, 0), (1, 1), (-1, 1)]:
            d = _ray_distance(sdf, p, np.tile(sign * ax[a], (len(p), 1)), 1.5)
            assert np.isfinite(d).all(), (env, sign, a)


def test_dresser_opens_two_drawers_out_of_its_front():
    for es in samples("dresser"):
        names = {o.name: o for o in es.scene.obstacles}
        for key in ("start_drawer", "goal_drawer"):
            k = es.scene.extras[key]
            for part in ("front", "bottom", "side_a", "side_b", "back"):
                assert f"drawer_{k}_{part}" in names
            assert f"drawer_{k}_closed" not in names
            # the opened drawer's front board stands in front of the dresser body
            top = names["dresser_top"]
            R = top.T[:3, :3]
            front_axis = R[:, 1]  # dresser local +y points out of its front
            body_front = top.center @ front_axis + top.half_extents[1]
            assert names[f"drawer_{k}_front"].center @ front_axis > body_front + 0.05
        assert es.scene.extras["start_drawer"] != es.scene.extras["goal_drawer"]


def test_cubby_merged_variant_removes_the_separator():
    merged = standard_neighbours = 0
    all_boards = {"cubby_back", "cubby_bottom", "cubby_top", "cubby_left", "cubby_right"} | set(SEPARATORS.values())
    for es in samples("cubby"):
        ex = es.scene.extras
        names = {o.name for o in es.scene.obstacles}
        a, b = ex["start_pocket"], ex["goal_pocket"]
        assert a != b
        pa = Region.from_dict(ex["pockets"][a])
        pb = Region.from_dict(ex["pockets"][b])
        segment = np.linspace(pa.center, pb.center, 200)
        sep = SEPARATORS.get((min(a, b), max(a, b)))
        if ex["variant"] == "merged":
            merged += 1
            assert sep is not None and ex["removed"] == sep
            assert names == all_boards - {sep}
            assert (es.scene.sdf(segment) > 0.0).all()  # a free straight line between the pockets
        else:
            assert ex["variant"] == "standard" and ex["removed"] is None
            assert names == all_boards
            if sep is not None:
                standard_neighbours += 1
                assert (es.scene.sdf(segment) < 0.0).any()  # the separator is in the way
    assert 10 <= merged <= 40
    assert standard_neighbours > 0


def test_cubby_follows_spec_ranges():
    for es in samples("cubby"):
        ex = es.scene.extras
        pockets = [Region.from_dict(p) for p in ex["pockets"]]
        for r in pockets:
            assert abs(r.yaw) <= math.pi / 18 + 1e-12
            assert 0.15 - 0.03 - 1e-9 <= 2 * r.half_extents[0] <= 0.55 + 1e-9  # back - front (- board)
        names = {o.name: o for o in es.scene.obstacles}
        assert 0.2 - 0.1 - 1e-9 <= names["cubby_bottom"].center[2] <= 0.3 + 1e-9
        assert 0.6 - 1e-9 <= names["cubby_top"].center[2] <= 0.8 + 1e-9
        t = 2 * names["cubby_top"].half_extents[2]
        assert 0.01 - 1e-9 <= t <= 0.03 + 1e-9


def test_tabletop_objects_rest_on_tables_and_are_apart():
    rng = np.random.default_rng(5)
    for es in samples("tabletop"):
        ex = es.scene.extras
        top = ex["table_top"]
        tables = [o for o in es.scene.obstacles if o.name.startswith("table")]
        objects = [o for o in es.scene.obstacles if o.name.startswith("object_")]
        assert 3 <= len(objects) <= 15 and len(objects) == ex["n_objects"]
        assert 0.0 <= top <= 0.4
        for t in tables:
            assert abs(t.center[2] + t.half_extents[2] - top) < 1e-12
        for o in objects:
            half_h = o.half_extents[2] if isinstance(o, Box) else o.height / 2
            assert abs(o.center[2] - half_h - top) < 1e-12  # bottom on the table top
            assert any(x0 <= o.center[0] <= x1 and y0 <= o.center[1] <= y1 for x0, x1, y0, y1 in ex["task_tables"])
            if isinstance(o, Cylinder):
                assert 0.05 - 1e-9 <= o.radius <= 0.15 + 1e-9 and 0.05 <= o.height <= 0.35
            else:
                assert all(0.025 - 1e-9 <= h <= 0.075 + 1e-9 for h in o.half_extents[:2])
                assert 0.025 <= o.half_extents[2] <= 0.175
        for i, a in enumerate(objects):
            pts = a.sample_surface(1500, rng)
            for b in objects[i + 1 :]:
                assert b.sdf(pts).min() >= 0.05 - 1e-6, (a.name, b.name)
    n_cyl = sum(isinstance(o, Cylinder) for es in samples("tabletop") for o in es.scene.obstacles)
    n_obj = sum(o.name.startswith("object_") for es in samples("tabletop") for o in es.scene.obstacles)
    assert 0.15 < n_cyl / n_obj < 0.45


def test_cabinet_doors_and_compartments():
    for es in samples("cabinet"):
        ex = es.scene.extras
        comps = [Region.from_dict(c) for c in ex["compartments"]]
        assert 2 <= len(comps) <= 4
        zs = [c.center[2] for c in comps]
        assert zs == sorted(zs)  # a vertical stack
        doors = [o for o in es.scene.obstacles if o.name.startswith("cabinet_door_")]
        assert len(doors) >= len(comps)
        assert ex["goal_compartment"] != ex["start_compartment"]
        # the goal compartment's doors stand open at least 90°: nothing in front of its opening
        g = comps[ex["goal_compartment"]]
        ax = _local_axes(g)
        hx, hy, hz = g.half_extents
        gx, gy, gz = np.meshgrid(
            np.linspace(0.03, 0.3, 6), np.linspace(-0.8, 0.8, 9) * hy, np.linspace(-0.8, 0.8, 5) * hz
        )
        front = (
            np.asarray(g.center)
            - (hx + gx.reshape(-1, 1)) * ax[0]
            + gy.reshape(-1, 1) * ax[1]
            + gz.reshape(-1, 1) * ax[2]
        )
        assert (es.scene.sdf(front) > 0).all()


def test_bin_candidates_above_objects():
    for es, T in candidates("bin", "targets"):
        p = T[:, :3, 3]
        for o in es.scene.obstacles:
            if "_object_" in o.name:
                assert (o.sdf(p) > 0.01).all()
        assert (p[:, 2] < es.scene.extras["goal_rim"]).all()
