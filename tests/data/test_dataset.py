"""BC samples from an expert file: shapes, classes, exact robot points, determinism, workers."""

import numpy as np
import pytest
import torch

from elmp.data.dataset import ROBOT, SCENE, TARGET, ExpertDataset
from elmp.policy.presets import get_preset


@pytest.fixture(scope="module")
def ds(generated):
    return ExpertDataset(str(generated[0]), "cpu", seed=0)


def test_sample_layout(ds):
    obs = get_preset("cpu").observation
    s = ds[5]
    assert len(ds) == ds.K * 49
    assert s["points"].shape == (obs.total, 4)
    cls = s["points"][:, 3]
    assert (cls == ROBOT).sum() == obs.n_robot and (cls == SCENE).sum() == obs.n_scene
    assert (cls == TARGET).sum() == obs.n_target
    torch.testing.assert_close(s["delta"], s["q_next"] - s["q"])
    assert s["q_norm"].abs().max() <= 1.0 and s["target"].shape == (12,)


def test_robot_points_equal_the_torch_surface_points_and_tool_follows_tcp(ds, model):
    k, t = 1, 10
    s = ds[k * 49 + t]
    q = torch.as_tensor(ds.trajectories[k, t][None])
    p = ds.problem(k)
    obs = ds.obs
    has_tool = p.tool is not None
    n_arm = obs.n_robot - (obs.n_tool if has_tool else 0)
    _, _, order = ds.builder._arm if has_tool else ds.builder._full
    robot = s["points"][: obs.n_robot, :3].numpy().astype(np.float64)
    raw = np.empty_like(robot)
    raw[order.numpy()] = robot  # undo the rank interleaving: link-major arm points, then the tool's
    ref = model.surface.points(model.frames(q), n_arm)[0].numpy()
    np.testing.assert_allclose(raw[:n_arm], ref, atol=1e-5)
    if has_tool:
        T = model.tcp(model.frames(q))[0].numpy()
        tool_tcp = (raw[n_arm:] - T[:3, 3]) @ T[:3, :3]
        assert np.abs(p.tool.sdf(tool_tcp)).max() < 1e-4  # on the tool's surface


def test_bank_rows_equal_the_per_sample_constants(generated, tmp_path, monkeypatch):
    monkeypatch.setenv("ELMP_CACHE", str(tmp_path))
    ds = ExpertDataset(str(generated[0]), "cpu", seed=2)
    bank = ds.bank()
    assert bank["scene"].shape == (ds.K, ds.obs.n_scene, 3)
    again = ExpertDataset(str(generated[0]), "cpu", seed=2).bank()  # from the cache file
    for k in range(ds.K):
        st = ds.statics(k)
        np.testing.assert_array_equal(bank["scene"][k].numpy(), st.scene)
        np.testing.assert_array_equal(again["target"][k].numpy(), st.target)
        assert bool(bank["has_tool"][k]) == st.has_tool
    assert len(list((tmp_path / "banks").iterdir())) == 1


def test_scene_and_target_points(ds):
    s = ds[0]
    p = ds.problem(0)
    pts = s["points"].numpy().astype(np.float64)
    scene = pts[pts[:, 3] == SCENE, :3]
    assert np.abs(p.scene.sdf(scene)).max() < 1e-4
    target = pts[pts[:, 3] == TARGET, :3]
    assert np.linalg.norm(target.mean(0) - np.asarray(p.target.position)) < 0.25


def test_deterministic_under_seed(generated):
    a, b = ExpertDataset(str(generated[0]), seed=3), ExpertDataset(str(generated[0]), seed=3)
    c = ExpertDataset(str(generated[0]), seed=4)
    torch.testing.assert_close(a[17]["points"], b[17]["points"])
    assert not torch.equal(a[17]["points"], c[17]["points"])
    torch.testing.assert_close(a[17]["q"], c[17]["q"])


def test_loader_workers_give_the_same_batches(ds):
    def batches(workers):
        dl = torch.utils.data.DataLoader(ds, batch_size=16, shuffle=False, num_workers=workers)
        return [b["points"] for _, b in zip(range(3), dl)]

    for x, y in zip(batches(0), batches(2)):
        torch.testing.assert_close(x, y)
