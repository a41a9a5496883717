"""The on-disk cache (elmp.cache) and what is cached in it: parsed URDFs, link hulls, the mesh
checker's self-collision pairs. A cached result must equal a fresh one exactly, and a broken
entry must be rebuilt, never read."""

import glob

import numpy as np
import pytest

from elmp import cache


def test_digest_is_content_keyed():
    a = np.arange(6.0)
    assert cache.digest(1, a, "x") == cache.digest(1, a.copy(), "x")
    assert cache.digest(1, a, "x") != cache.digest(1, a.reshape(2, 3), "x")  # shape counts
    assert cache.digest(1, a, "x") != cache.digest(1, a.astype(np.float32), "x")  # dtype counts
    assert cache.digest({"b": 1, "a": 2}) == cache.digest({"a": 2, "b": 1})
    assert cache.digest(b"ab", b"c") != cache.digest(b"a", b"bc")  # parts are separated


def test_entries_round_trip_and_broken_ones_read_as_missing(tmp_path):
    p = str(tmp_path / "e.json")
    assert cache.load_json(p) is None
    cache.save_json(p, {"a": [1, 2]})
    assert cache.load_json(p) == {"a": [1, 2]}
    with open(p, "w") as f:
        f.write('{"a": [1, ')  # a torn write
    assert cache.load_json(p) is None
    z = str(tmp_path / "e.npz")
    cache.save_npz(z, {"v": np.eye(3)})
    np.testing.assert_array_equal(cache.load_npz(z)["v"], np.eye(3))
    with open(z, "wb") as f:
        f.write(b"PK\x03\x04 not a zip")
    assert cache.load_npz(z) is None
    assert not glob.glob(str(tmp_path / "*.tmp*"))  # no temporaries left behind


def _fields_equal(a, b):
    for name in a.__dataclass_fields__:
        x, y = getattr(a, name), getattr(b, name)
        if isinstance(x, np.ndarray):
            np.testing.assert_array_equal(x, y, err_msg=name)
        elif name == "collision_meshes":
            assert x.keys() == y.keys()
            for k in x:
                for m, n in zip(x[k], y[k], strict=True):
                    assert (m.path, m.scale) == (n.path, n.scale)
                    np.testing.assert_array_equal(m.T_link_mesh, n.T_link_mesh)
        else:
            assert x == y, name


def test_urdf_parse_from_cache_equals_a_fresh_parse(tmp_path, monkeypatch):
    from elmp.robot import description

    monkeypatch.setenv("ELMP_CACHE", str(tmp_path))
    fresh = description.load_robot.__wrapped__(description.ROBOTS["panda"])
    [entry] = glob.glob(str(tmp_path / "urdf" / "*.json"))
    cached = description.load_robot.__wrapped__(description.ROBOTS["panda"])
    _fields_equal(fresh, cached)
    with open(entry, "w") as f:
        f.write("garbage")
    _fields_equal(fresh, description.load_robot.__wrapped__(description.ROBOTS["panda"]))  # rebuilt, not read
    assert cache.load_json(entry) is not None


def test_unknown_tcp_parent_names_the_field(tmp_path, monkeypatch):
    from elmp.errors import InputError
    from elmp.robot import description

    monkeypatch.setenv("ELMP_CACHE", str(tmp_path))
    with pytest.raises(InputError, match="tcp_parent"):
        description.from_urdf(
            description.panda_urdf_path(), name="p", joint_names=[f"panda_joint{i}" for i in range(1, 8)],
            lower=description.PANDA_LOWER, upper=description.PANDA_UPPER, velocity_limits=description.PANDA_VELOCITY,
            neutral=description.PANDA_NEUTRAL, flange="panda_link8", tcp_parent="no_such_link", tcp_offset=np.eye(4),
            fixed_joint_values={"panda_finger_joint1": 0.04, "panda_finger_joint2": 0.04},
        )  # fmt: skip


def test_mesh_checker_from_cache_equals_a_fresh_one(tmp_path, monkeypatch, robot):
    from elmp.robot import spheres
    from elmp.robot.mesh_checker import MeshCollisionChecker

    monkeypatch.setenv("ELMP_CACHE", str(tmp_path))
    monkeypatch.setattr(cache, "PACKAGED", str(tmp_path / "no-shipped-entries"))  # build, then read back
    spheres.link_hulls.cache_clear()
    fresh = MeshCollisionChecker(robot, n_pair_samples=60)
    assert len(glob.glob(str(tmp_path / "hulls-*.npz"))) == 1
    assert len(glob.glob(str(tmp_path / "self-pairs-*.json"))) == 1
    spheres.link_hulls.cache_clear()
    warm = MeshCollisionChecker(robot, n_pair_samples=60)
    assert warm.self_pairs == fresh.self_pairs
    np.testing.assert_array_equal(warm.hull_centre, fresh.hull_centre)
    np.testing.assert_array_equal(warm.hull_radius, fresh.hull_radius)
    for (n1, d1), (n2, d2) in zip(warm.hull_planes, fresh.hull_planes, strict=True):
        np.testing.assert_array_equal(n1, n2)
        np.testing.assert_array_equal(d1, d2)
    # the same verdicts, and the hull data is the trimesh hull of the link meshes
    q = np.array([0.0, 0.3, 0.0, -2.0, 0.0, 2.2, 0.8])
    assert warm.check(q).free == fresh.check(q).free
    name = robot.collision_links[0]
    V, F, N = spheres.link_hulls(robot)[name]
    hull = spheres.load_link_mesh(robot, name).convex_hull
    np.testing.assert_array_equal(V, hull.vertices)
    np.testing.assert_array_equal(F, hull.faces)
    other = MeshCollisionChecker(robot, n_pair_samples=61)  # another parameter: another entry
    assert len(glob.glob(str(tmp_path / "self-pairs-*.json"))) == 2 and other.self_pairs is not None
    spheres.link_hulls.cache_clear()


def test_a_fresh_install_reads_the_shipped_entries_and_builds_nothing(tmp_path, monkeypatch, robot):
    """With an empty cache folder the default Panda's hulls, spheres and self pairs come from the
    package (``elmp/derived``): no mesh is loaded, no sphere fitted, no pair sampled. If this fails
    after a change to their inputs, ``python -m elmp.robot.shipped`` rewrites them."""
    from elmp.robot import mesh_checker, spheres

    monkeypatch.setenv("ELMP_CACHE", str(tmp_path))

    def no_build(*a, **k):
        raise AssertionError("built although the package ships this entry")

    monkeypatch.setattr(spheres, "load_link_mesh", no_build)
    monkeypatch.setattr(spheres, "build_sphere_model", no_build)
    monkeypatch.setattr(mesh_checker.MeshCollisionChecker, "_self_pairs", no_build)
    spheres.link_hulls.cache_clear()
    spheres.sphere_model.cache_clear()
    from elmp.robot import surface

    saved = dict(surface._DENSE)
    surface._DENSE.clear()
    try:
        sm = spheres.sphere_model(robot)
        mc = mesh_checker.MeshCollisionChecker(robot)
        local, area = surface._dense_samples(robot, robot.collision_links, surface.DENSE_PER_LINK, 0)
        assert sm.count > 0 and len(mc.self_pairs) > 0 and len(local) == len(robot.collision_links)
    finally:
        spheres.link_hulls.cache_clear()
        spheres.sphere_model.cache_clear()
        surface._DENSE.clear()
        surface._DENSE.update(saved)


def test_surface_samples_from_the_cache_equal_fresh_ones(tmp_path, monkeypatch, robot):
    from elmp.robot import surface

    monkeypatch.setenv("ELMP_CACHE", str(tmp_path))
    monkeypatch.setattr(cache, "PACKAGED", str(tmp_path / "no-shipped-entries"))
    links = robot.collision_links[:3]
    saved = dict(surface._DENSE)
    surface._DENSE.clear()
    try:
        fresh = surface._dense_samples(robot, links, 256, 0)
        assert len(glob.glob(str(tmp_path / "surface-*.npz"))) == 1
        surface._DENSE.clear()
        warm = surface._dense_samples(robot, links, 256, 0)
        for n in links:
            np.testing.assert_array_equal(warm[0][n], fresh[0][n])
            assert warm[1][n] == fresh[1][n]
    finally:
        surface._DENSE.clear()
        surface._DENSE.update(saved)


def test_a_folder_entry_comes_before_the_shipped_one(tmp_path, monkeypatch):
    monkeypatch.setenv("ELMP_CACHE", str(tmp_path))
    shipped = tmp_path / "shipped"
    shipped.mkdir()
    monkeypatch.setattr(cache, "PACKAGED", str(shipped))
    cache.save_json(str(shipped / "e.json"), {"from": "package"})
    assert cache.load_json(str(tmp_path / "e.json")) == {"from": "package"}
    cache.save_json(str(tmp_path / "e.json"), {"from": "folder"})
    assert cache.load_json(str(tmp_path / "e.json")) == {"from": "folder"}
    assert cache.load_json(str(tmp_path.parent / "elsewhere.json")) is None  # outside the folder: never shipped
