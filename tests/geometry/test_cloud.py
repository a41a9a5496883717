"""Point-cloud scenes: the loaders (npy / ply / pcd and their bad inputs), the problem-file form,
the compiled lookup against brute force, and the differentiable distance against finite
differences."""

import json

import numpy as np
import pytest
import torch

from elmp.errors import InputError
from elmp.geometry.cloud import PointCloud, default_radius, load_cloud
from elmp.geometry.compiled import CLOUD_CAP, cloud_min, grid_arrays
from elmp.geometry.primitives import Box
from elmp.geometry.sdf import pack_scenes, scene_sdf
from elmp.types import Scene

RNG = np.random.default_rng(0)
PTS = RNG.uniform([-0.4, -0.3, 0.0], [0.4, 0.3, 0.6], (3000, 3))


def brute(c, r, pts, rho):
    return (np.linalg.norm(c[:, None] - pts[None], axis=-1).min(1) - r - rho).min()


# ---------------------------------------------------------------------------- loading
def test_npy_ply_pcd_load_the_same_points(tmp_path):
    import trimesh
    from pypcd4 import PointCloud as PCD

    np.save(tmp_path / "c.npy", PTS)
    trimesh.PointCloud(PTS).export(tmp_path / "c.ply")
    PCD.from_xyz_points(PTS.astype(np.float32)).save(str(tmp_path / "c.pcd"))
    a = load_cloud(tmp_path / "c.npy")
    assert np.array_equal(a, PTS) and not a.flags.writeable
    assert np.allclose(load_cloud(tmp_path / "c.ply"), PTS)
    assert np.allclose(load_cloud(tmp_path / "c.pcd"), PTS, atol=1e-6)  # float32 in the file


def test_a_pcd_with_invalid_returns_drops_them(tmp_path):
    from pypcd4 import PointCloud as PCD

    pts = PTS[:10].astype(np.float32).copy()
    pts[3] = np.nan  # an organised cloud's missing return
    PCD.from_xyz_points(pts).save(str(tmp_path / "c.pcd"))
    assert load_cloud(tmp_path / "c.pcd").shape == (9, 3)


@pytest.mark.parametrize(
    "name, content, message",
    [
        ("c.npy", np.zeros((0, 3)), "empty"),
        ("c.npy", np.zeros((5, 2)), r"\(N, 3\) array"),
        ("c.npy", np.array([[0, 0, np.nan]]), "not finite"),
        ("c.npy", np.array([[0, 0, 1e4]]), "metres"),
        ("c.npy", b"not numpy", "not a readable .npy"),
        ("c.ply", b"ply\nformat nonsense\n", "not a readable .ply"),
        ("c.pcd", b"# .PCD v0.7\nFIELDS x y\n", "not a readable .pcd"),
        ("c.xyz", b"0 0 0\n", "unknown point-cloud format"),
    ],
)  # fmt: skip
def test_bad_cloud_files_name_the_file(tmp_path, name, content, message):
    path = tmp_path / name
    if isinstance(content, bytes):
        path.write_bytes(content)
    else:
        np.save(path, content)
        path = tmp_path / name  # np.save keeps a .npy name
    with pytest.raises(InputError, match=message) as e:
        load_cloud(path)
    assert str(path) in str(e.value)


def test_a_pickled_npy_is_refused(tmp_path):
    np.save(tmp_path / "c.npy", np.array([{"a": 1}], dtype=object), allow_pickle=True)
    with pytest.raises(InputError, match="not a readable .npy"):
        load_cloud(tmp_path / "c.npy")


def test_problem_file_form_round_trips_with_a_relative_path(tmp_path):
    np.save(tmp_path / "cloud.npy", PTS)
    d = {"point_cloud": {"path": "cloud.npy", "point_radius": 0.004}}
    s = Scene.from_dict(d, base_dir=str(tmp_path))
    assert s.cloud.radius == 0.004 and np.array_equal(s.cloud.points, PTS)
    assert s.to_dict()["point_cloud"] == {"path": str(tmp_path / "cloud.npy"), "point_radius": 0.004}
    inline = Scene.from_dict({"point_cloud": {"points": PTS[:5].tolist()}, "obstacles": []})
    assert inline.cloud.radius == default_radius(PTS[:5])
    assert Scene.from_dict(json.loads(json.dumps(inline.to_dict()))) == inline
    bad_forms = [
        ({"point_cloud": {}}, "scene.point_cloud"),
        ({"point_cloud": {"path": "a.npy", "points": []}}, "scene.point_cloud"),
        ({"point_cloud": {"points": [[0, 0, 0]], "point_radius": "1"}}, "scene.point_cloud.point_radius"),
        ({"point_cloud": {"points": [], "x": 1}}, "scene.point_cloud"),
        ({"point_cloud": {"points": []}}, "scene.point_cloud.points"),
    ]
    for bad, field in bad_forms:
        with pytest.raises(InputError) as e:
            Scene.from_dict(bad)
        assert e.value.field == field, (bad, e.value.field)


def test_load_problems_resolves_the_cloud_next_to_the_file(tmp_path):
    from elmp.problems.io import load_problems, save_problems
    from elmp.problems.sampling import sample_problems

    p = sample_problems("tabletop", 1, seed=0)[0].to_dict()
    sub = tmp_path / "set"
    sub.mkdir()
    np.save(sub / "cloud.npy", PTS)
    p["scene"] = {"point_cloud": {"path": "cloud.npy"}}
    (sub / "p.json").write_text(json.dumps({"format": "elmp.problems/1", "problems": [p]}))
    ps = load_problems(sub / "p.json")
    assert np.array_equal(ps.problems[0].scene.cloud.points, PTS)
    save_problems(ps, tmp_path / "copy.json")  # written elsewhere: the path is absolute, so it still loads
    assert load_problems(tmp_path / "copy.json").problems[0].scene == ps.problems[0].scene


# ---------------------------------------------------------------------------- distances
@pytest.mark.parametrize("seed", range(5))
def test_compiled_lookup_equals_brute_force(seed):
    rng = np.random.default_rng(seed)
    pc = PointCloud(PTS, radius=0.003)
    g = pc.grid
    for _ in range(300):
        n = int(rng.integers(1, 6))
        c = rng.uniform([-1.0, -1.0, -0.6], [1.0, 1.0, 1.2], (n, 3))  # inside, near and outside the grid
        r = rng.uniform(0.0, 0.12, n)
        want = brute(c, r, PTS, 0.003)
        got = cloud_min(c, r, *g, -1e9)
        assert got == pytest.approx(min(want, CLOUD_CAP), abs=1e-9) or (want > CLOUD_CAP and got == CLOUD_CAP)


def test_compiled_lookup_exits_early_below_the_threshold():
    pc = PointCloud(PTS, radius=0.0)
    c, r = PTS[:2] + 1e-3, np.full(2, 0.01)
    assert cloud_min(c, r, *pc.grid, 0.0) < 0.0


def test_grid_cell_bounds_never_exceed_the_true_distance():
    lo, h, dims, start, pts, free, _ = grid_arrays(PTS, 0.0)
    ijk = np.stack(np.meshgrid(*[np.arange(n) for n in dims], indexing="ij"), -1).reshape(-1, 3)
    pick = np.random.default_rng(1).choice(len(ijk), 400, replace=False)
    corners = lo + ijk[pick] * h[0]
    for dx in (0.0, 1.0):  # two opposite corners of each sampled cell
        q = corners + dx * h[0]
        true = np.linalg.norm(q[:, None] - PTS[None], axis=-1).min(1)
        assert (free[pick] <= true + 1e-12).all()


def test_scene_sdf_of_a_cloud_and_its_gradient():
    pc = PointCloud(PTS, radius=0.002)
    packed = pack_scenes([Scene((), {}, pc), Scene((Box((0, 0, -1), (1, 0, 0, 0), (0.1, 0.1, 0.1)),))],
                         dtype=torch.float64)  # fmt: skip
    x = torch.tensor(RNG.uniform(-0.6, 0.8, (2, 20, 3)), dtype=torch.float64, requires_grad=True)
    d = scene_sdf(x, packed)
    want = np.linalg.norm(x[0].detach().numpy()[:, None] - PTS[None], axis=-1).min(1) - 0.002
    assert np.allclose(d[0].detach().numpy(), want)
    assert d[1].detach().min() > 0.3  # the primitive row is the box's SDF, not the cloud's
    d[0].sum().backward()
    g = x.grad[0].numpy()
    eps = 1e-6
    for k in range(3):  # finite differences on one coordinate of each query
        xp = x.detach().clone()
        xp[0, :, k] += eps
        xm = x.detach().clone()
        xm[0, :, k] -= eps
        num = (scene_sdf(xp, packed)[0] - scene_sdf(xm, packed)[0]).numpy() / (2 * eps)
        assert np.allclose(g[:, k], num, atol=1e-5)
    assert packed.index(torch.tensor([1, 0, 0])).clouds == (None, pc, pc)


# ---------------------------------------------------------------------------- depth images
def test_depth_to_cloud_inverts_the_pinhole_projection():
    from elmp.geometry.cloud import depth_to_cloud
    from elmp.geometry.transforms import pose_to_matrix_np

    H, W, fx, fy, cx, cy = 6, 8, 50.0, 40.0, 3.7, 2.2
    rng = np.random.default_rng(2)
    depth = rng.uniform(0.5, 2.0, (H, W))
    depth[1, 2] = 0.0  # no return
    depth[4, 5] = np.nan
    T = pose_to_matrix_np([0.3, -0.2, 1.1], [0.5, 0.5, -0.5, 0.5])
    pts = depth_to_cloud(depth, fx, fy, cx, cy, T)
    assert pts.shape == (H * W - 2, 3)
    cam = (pts - T[:3, 3]) @ T[:3, :3]  # back into the camera frame, then project
    u, v = fx * cam[:, 0] / cam[:, 2] + cx, fy * cam[:, 1] / cam[:, 2] + cy
    valid = np.flatnonzero(np.isfinite(depth.reshape(-1)) & (depth.reshape(-1) > 0))
    assert np.allclose(u, valid % W) and np.allclose(v, valid // W)
    assert np.allclose(cam[:, 2], depth.reshape(-1)[valid])
    assert len(depth_to_cloud(depth, fx, fy, cx, cy, max_depth=1.0)) == int(((depth > 0) & (depth <= 1.0)).sum())
    bad = [({"fx": 0.0}, "fx"), ({"cy": np.nan}, "cy"), ({"T_world_camera": np.ones((4, 4))}, "T_world_camera")]
    for kw, field in bad:
        args = {"fx": fx, "fy": fy, "cx": cx, "cy": cy, **kw}
        with pytest.raises(InputError) as e:
            depth_to_cloud(depth, **args)
        assert e.value.field == field


def test_depth_cloud_cli_png_in_millimetres(tmp_path):
    from PIL import Image

    from elmp.cli import main

    depth_mm = np.full((4, 5), 1500, dtype=np.uint16)
    depth_mm[0, 0] = 0
    Image.fromarray(depth_mm).save(tmp_path / "d.png")
    rc = main(["depth-cloud", str(tmp_path / "d.png"), "--fx", "10", "--fy", "10", "--cx", "2", "--cy", "1.5",
               "--camera-pose", "0", "0", "1", "1", "0", "0", "0", "--out", str(tmp_path / "c.npy")])  # fmt: skip
    assert rc == 0
    pts = np.load(tmp_path / "c.npy")
    assert pts.shape == (19, 3) and np.allclose(pts[:, 2], 2.5)  # 1.5 m in front of a camera at z = 1
    (tmp_path / "bad.png").write_bytes(b"not a png")
    assert main(["depth-cloud", str(tmp_path / "bad.png"), "--fx", "1", "--fy", "1", "--cx", "0", "--cy", "0",
                 "--out", str(tmp_path / "c2.npy")]) == 2  # fmt: skip
    assert not (tmp_path / "c2.npy").exists()


def test_a_compressed_pcd_loads_and_its_sizes_are_checked(tmp_path):
    """binary_compressed PCD (LZF, column-major): loads; sizes that disagree with the header
    (an uncompressed size of 10^9 bytes for 300 points) are refused before pypcd4 allocates."""
    import lzf

    pts = np.round(RNG.uniform(-0.5, 0.5, (300, 3)), 2).astype(np.float32)
    raw = np.ascontiguousarray(pts.T).tobytes()
    comp = lzf.compress(raw, 2 * len(raw) + 16)
    head = (b"VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH 300\nHEIGHT 1\n"
            b"VIEWPOINT 0 0 0 1 0 0 0\nPOINTS 300\nDATA binary_compressed\n")  # fmt: skip
    (tmp_path / "c.pcd").write_bytes(head + np.array([len(comp), len(raw)], dtype="<u4").tobytes() + comp)
    assert np.allclose(load_cloud(tmp_path / "c.pcd"), pts)
    (tmp_path / "b.pcd").write_bytes(head + np.array([len(comp), 10**9], dtype="<u4").tobytes() + comp)
    with pytest.raises(InputError, match="sizes do not match"):
        load_cloud(tmp_path / "b.pcd")


def test_read_depth_image_png_millimetres_npy_metres_and_refusals(tmp_path):
    from PIL import Image

    from elmp.errors import InputError
    from elmp.geometry.cloud import read_depth_image

    mm = np.array([[0, 1000], [2500, 65535]], dtype=np.uint16)
    Image.fromarray(mm).save(tmp_path / "d.png")
    np.testing.assert_array_equal(read_depth_image(str(tmp_path / "d.png")), mm.astype(np.float64) * 0.001)
    np.save(tmp_path / "d.npy", np.array([[0.5, 1.0]]))
    np.testing.assert_array_equal(read_depth_image(str(tmp_path / "d.npy"), depth_scale=2.0), [[1.0, 2.0]])
    with pytest.raises(InputError, match="depth_scale"):
        read_depth_image(str(tmp_path / "d.npy"), depth_scale=0.0)
    np.save(tmp_path / "cube.npy", np.zeros((2, 2, 2)))
    with pytest.raises(InputError, match="H x W"):
        read_depth_image(str(tmp_path / "cube.npy"))
    (tmp_path / "d.tif").write_bytes(b"x")
    with pytest.raises(InputError, match="unknown depth-image format"):
        read_depth_image(str(tmp_path / "d.tif"))
    (tmp_path / "bad.png").write_bytes(b"not a png")
    with pytest.raises(InputError, match="not a readable .png"):
        read_depth_image(str(tmp_path / "bad.png"))


def test_a_npy_header_numpy_cannot_tokenize_is_refused_naming_the_file(tmp_path):
    import io

    from elmp.errors import InputError
    from elmp.geometry.cloud import load_cloud

    buf = io.BytesIO()
    np.save(buf, np.zeros((300, 3)))
    bad = buf.getvalue().replace(b"(300, 3)", "\u00d7300, 3)".encode("latin-1"), 1)  # (the fuzz test's case)
    (tmp_path / "c.npy").write_bytes(bad)
    with pytest.raises(InputError, match="not a readable .npy file") as e:
        load_cloud(str(tmp_path / "c.npy"))
    assert "c.npy" in str(e.value)
