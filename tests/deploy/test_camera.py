"""The simulated depth camera: exact back-projection of clean renders, the pybullet view convention,
the sensor model's statistics (noise, dropout, edge artefacts), determinism and bad input."""

import numpy as np
import pytest
import torch

from elmp.deploy.camera import (
    BACKGROUND,
    ROBOT_LABEL,
    SCENE_LABEL,
    CameraConfig,
    Intrinsics,
    SimWorld,
    apply_sensor_model,
    back_project,
    depth_edges,
    edge_filter,
    gl_view_projection,
    look_at,
)
from elmp.errors import InputError
from elmp.geometry.primitives import Box, Cylinder, Sphere
from elmp.types import Scene

BOX = Box((0.6, 0.2, 0.2), (0.9238795, 0.0, 0.0, 0.3826834), (0.1, 0.15, 0.08))  # yawed 45 degrees
Q_AWAY = np.array([0.0, -1.2, 0.0, -2.8, 0.0, 1.6, 0.75])  # folded back, in view beside the box


@pytest.fixture(scope="module")
def world():
    torch.set_num_threads(1)
    w = SimWorld()
    w.set_problem(Scene((BOX,)), None)
    w.set_state(Q_AWAY)
    yield w
    w.close()


CYLINDER = Cylinder((0.6, 0.2, 0.2), (0.9238795, 0.3826834, 0.0, 0.0), 0.08, 0.2)  # tilted 45 degrees
BALL = Sphere((0.6, 0.2, 0.2), (1.0, 0.0, 0.0, 0.0), 0.1)


@pytest.mark.parametrize("prim, size", [(BOX, (160, 120)), (BOX, (97, 61)), (CYLINDER, (160, 120)), (BALL, (160, 120))])
def test_clean_render_back_projects_onto_the_surface(world, prim, size):
    world.set_problem(Scene((prim,)), None)
    world.set_state(Q_AWAY)
    cfg = CameraConfig(width=size[0], height=size[1], eye=(1.6, 0.8, 1.0), target=(0.6, 0.2, 0.2), fov_deg=60)
    fr = world.render(cfg)
    assert fr.depth.shape == (size[1], size[0]) and fr.depth.dtype == np.float32
    pts, pix = fr.points(return_pixels=True)
    assert len(pts) == int((fr.depth > 0).sum())
    lab = fr.labels.reshape(-1)[pix]
    scene = pts[lab == SCENE_LABEL]
    assert len(scene) > 100 and (lab == ROBOT_LABEL).sum() > 50  # the box and the robot are both in view
    # boxes exact to float precision (the renderer's half-pixel shift is compensated); curved
    # primitives within their tessellation (0.1 mm here)
    assert np.abs(prim.sdf(scene)).max() < (1e-5 if prim is BOX else 1e-4)
    # background pixels carry no depth, and every valid pixel is labelled
    assert np.all(fr.depth[fr.labels == BACKGROUND] == 0) and np.all(fr.labels[fr.depth > 0] != BACKGROUND)


def test_view_matrix_matches_pybullet_look_at():
    import pybullet as pb

    cfg = CameraConfig(eye=(1.2, -0.7, 0.9), target=(0.4, 0.1, 0.2))
    view, _ = gl_view_projection(cfg)
    ref = pb.computeViewMatrix(list(cfg.eye), list(cfg.target), list(cfg.up))
    np.testing.assert_allclose(view, ref, atol=1e-6)
    T = look_at(cfg.eye, cfg.target)
    np.testing.assert_allclose(T[:3, :3].T @ T[:3, :3], np.eye(3), atol=1e-12)
    fwd = np.subtract(cfg.target, cfg.eye)
    np.testing.assert_allclose(T[:3, 2], fwd / np.linalg.norm(fwd), atol=1e-12)  # z: the optical axis
    assert T[2, 1] < 0  # y points down in the image


def test_back_project_inverts_the_pinhole_model():
    K = Intrinsics.from_fov(40, 30, 50.0)
    T = look_at((0.5, -1.0, 1.0), (0.5, 0.0, 0.2))
    rng = np.random.default_rng(0)
    depth = rng.uniform(0.5, 2.0, (30, 40))
    depth[3, 4] = 0.0
    depth[5, 6] = np.nan
    pts, pix = back_project(depth, K, T, return_pixels=True)
    assert pts.shape == (30 * 40 - 2, 3) and 3 * 40 + 4 not in pix and 5 * 40 + 6 not in pix
    cam = (pts - T[:3, 3]) @ T[:3, :3]  # back into the camera frame
    v, u = np.divmod(pix, 40)
    np.testing.assert_allclose(cam[:, 2], depth.reshape(-1)[pix])
    np.testing.assert_allclose(K.fx * cam[:, 0] / cam[:, 2] + K.cx, u, atol=1e-9)  # OpenCV: centres at integers
    np.testing.assert_allclose(K.fy * cam[:, 1] / cam[:, 2] + K.cy, v, atol=1e-9)
    # the same points as the depth-cloud command's back-projection of the same image and intrinsics
    from elmp.geometry.cloud import depth_to_cloud

    np.testing.assert_allclose(depth_to_cloud(depth, K.fx, K.fy, K.cx, K.cy, T), pts, atol=1e-12)


def test_noise_and_dropout_statistics_as_configured():
    H, W = 200, 200
    clean = np.where(np.arange(W)[None, :] < W // 2, 1.0, 2.0) * np.ones((H, 1))  # two planes, 1 m and 2 m
    cfg = CameraConfig(width=W, height=H, noise_std=0.004, noise_quadratic=0.002, dropout=0.1)
    d = apply_sensor_model(clean, cfg, np.random.default_rng(3)).astype(np.float64)
    valid = d > 0
    assert abs((~valid).mean() - 0.1) < 0.01  # dropout rate
    for z in (1.0, 2.0):
        sel = valid & (clean == z)
        err = d[sel] - z
        sigma = 0.004 + 0.002 * z * z
        assert abs(err.mean()) < 3 * sigma / np.sqrt(sel.sum())
        assert abs(err.std() / sigma - 1) < 0.03
    clean_only = apply_sensor_model(clean, cfg.clean(), np.random.default_rng(3))
    np.testing.assert_array_equal(clean_only, clean.astype(np.float32))


def test_edge_artefacts_only_at_depth_discontinuities():
    H, W = 60, 80
    clean = np.full((H, W), 2.0)
    clean[20:40, 30:50] = 1.0  # a square 1 m in front of a wall
    clean[:, :5] = 0.0  # no return on the left
    edge, lo, hi = depth_edges(clean, 0.05)
    inner = np.zeros((H, W), dtype=bool)
    inner[20:40, 30:50] = True
    assert edge[20, 35] and edge[19, 35] and not edge[30, 40] and not edge[10, 60] and edge[10, 5]
    assert edge.sum() == (4 * 20 - 4) + 4 * 20 + H  # the square's inner and outer outline + the column by no return
    flying = apply_sensor_model(clean, CameraConfig(width=W, height=H, edge_flying=1.0), np.random.default_rng(0))
    changed = flying != clean.astype(np.float32)
    assert changed.any() and not (changed & ~edge).any()  # only edge pixels move ...
    sq = edge & ~(clean == 0)
    assert np.all((flying[sq] >= lo[sq] - 1e-6) & (flying[sq] <= hi[sq] + 1e-6))  # ... between fg and bg
    between = flying[20, 35 : 45 + 1]
    assert np.all((between >= 1.0) & (between <= 2.0))
    invalid = apply_sensor_model(clean, CameraConfig(width=W, height=H, edge_invalid=1.0), np.random.default_rng(0))
    assert np.all(invalid[edge] == 0) and np.all(invalid[~edge] == clean[~edge])


def test_edge_filter_removes_flying_pixels():
    H, W = 60, 80
    clean = np.full((H, W), 2.0)
    clean[20:40, 30:50] = 1.0
    clean[:, :5] = 0.0
    cfg = CameraConfig(width=W, height=H, edge_flying=1.0, noise_std=0.002)
    d = apply_sensor_model(clean, cfg, np.random.default_rng(1))
    mid = (d > 1.05) & (d < 1.95)
    assert mid.sum() > 50  # flying pixels between the square and the wall
    f = edge_filter(d, 0.05)
    assert not ((f > 1.05) & (f < 1.95)).any()
    assert (f > 0).sum() > 0.85 * (clean > 0).sum()  # only the silhouettes go
    assert np.all(f[:, 5][5:-5] > 0)  # a pixel next to no return is not an edge of the filter


def test_render_is_deterministic_given_the_seed(world):
    world.set_problem(Scene((BOX,)), None)
    world.set_state(Q_AWAY)
    cfg = CameraConfig(width=64, height=48, eye=(1.6, 0.8, 1.0), target=(0.6, 0.2, 0.2), noise_std=0.003,
                       dropout=0.05, edge_flying=0.5, edge_invalid=0.2)  # fmt: skip
    a = world.render(cfg, np.random.default_rng(7)).depth
    b = world.render(cfg, np.random.default_rng(7)).depth
    c = world.render(cfg, np.random.default_rng(8)).depth
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)


@pytest.mark.parametrize(
    "kw, field",
    [
        ({"width": 0}, "camera.width"),
        ({"height": 2.5}, "camera.height"),
        ({"fov_deg": 190.0}, "camera.fov_deg"),
        ({"near": 0.0}, "camera.near"),
        ({"far": 0.05}, "camera.far"),
        ({"dropout": 1.5}, "camera.dropout"),
        ({"noise_std": -0.1}, "camera.noise_std"),
        ({"noise_std": float("nan")}, "camera.noise_std"),
        ({"eye": (0.6, 0.0, 0.3)}, "camera.target"),
        ({"eye": (0.6, 0.0, 1.0), "up": (0.0, 0.0, 1.0)}, "camera.up"),
        ({"eye": (1.0, 2.0)}, "camera.eye"),
    ],
)
def test_bad_camera_configuration_names_the_field(kw, field):
    with pytest.raises(InputError) as e:
        CameraConfig(**kw)
    assert e.value.field == field


def test_bad_back_projection_input():
    K = Intrinsics.from_fov(4, 3, 60.0)
    with pytest.raises(InputError, match="depth"):
        back_project(np.ones((4, 3)), K, np.eye(4))
    with pytest.raises(InputError, match="T_world_camera"):
        back_project(np.ones((3, 4)), K, np.full((4, 4), np.nan))


def test_config_round_trips_through_a_dict():
    cfg = CameraConfig(width=32, height=24, noise_std=0.002, name="wrist")
    assert CameraConfig.from_dict(cfg.to_dict()) == cfg
    with pytest.raises(InputError, match="unknown field"):
        CameraConfig.from_dict({"widht": 3})
