"""Expert data generation: every trajectory correct, kill -9 resumable, order- and backend-independent."""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch

from elmp.data.generate import GenerateConfig, SampleSpec, done_indices, generate, read_rows
from elmp.geometry.transforms import rotation_angle_between_np
from elmp.timing import uniform_limits_respected
from elmp.types import Problem

SPEC = SampleSpec("mixed", 8, seed=7)  # the spec of the `generated` fixture (tests/conftest.py)


def _interp3(traj):
    t = np.linspace(0, 1, 4)[:-1]
    pts = [a + s * (b - a) for a, b in zip(traj[:-1], traj[1:]) for s in t]
    return np.array(pts + [traj[-1]])


def test_every_trajectory_is_correct(generated, robot, model, checker):
    out, summary = generated
    rows, rejected, attrs = read_rows(str(out))
    assert attrs["format"] == "elmp.expert/1" and attrs["code_version"]
    assert len(rows) + len(rejected) == SPEC.n and summary.succeeded == len(rows) >= 5
    assert not os.path.exists(str(out) + ".parts")  # merged and cleaned up
    for r in rows:
        p = Problem.from_dict(__import__("json").loads(r["problem_json"]))
        traj = r["trajectory"].astype(np.float64)
        assert traj.shape == (50, 7) and r["problem_id"] == p.id
        np.testing.assert_allclose(traj[0], p.start, atol=1e-6)
        robot.check_within_limits(traj, "trajectory", tol=1e-5)
        assert uniform_limits_respected(traj, r["dt"], slack=1.0001)  # (float32 storage)
        T = model.tcp(model.frames(torch.as_tensor(traj[-1:])))[0].numpy()
        assert np.linalg.norm(T[:3, 3] - p.target.matrix[:3, 3]) < 0.01
        assert np.degrees(rotation_angle_between_np(T[:3, :3], p.target.matrix[:3, :3])) < 15
        dense = _interp3(traj)
        reps = checker.check_many(dense, p.scene, p.tool)
        assert all(x.free for x in reps), (p.id, [x for x in reps if not x.free][:1])


def test_rerun_skips_everything(generated):
    out, _ = generated
    s = generate(SPEC, str(out), GenerateConfig(workers=2), progress=False)
    assert s.done == 0 and s.skipped == SPEC.n


def test_same_records_for_same_seeds_whatever_the_worker_count(generated, tmp_path):
    out, _ = generated
    out1 = tmp_path / "one.h5"
    generate(SampleSpec("mixed", 4, seed=7), str(out1), GenerateConfig(workers=1, shard_size=100), progress=False)
    a = {r["index"]: r for r in read_rows(str(out))[0]}
    b = {r["index"]: r for r in read_rows(str(out1))[0]}
    assert b and set(b) <= set(a)
    for i in b:
        np.testing.assert_array_equal(a[i]["trajectory"], b[i]["trajectory"])
        assert a[i]["problem_json"] == b[i]["problem_json"] and a[i]["seed"] == b[i]["seed"]


def _cli(out, n):
    exe = Path(sys.executable).with_name("elmp")
    return [
        str(exe),
        "generate-data",
        "--env",
        "mixed",
        "--n",
        str(n),
        "--seed",
        "3",
        "--out",
        str(out),
        "--workers",
        "2",
        "--shard-size",
        "2",
        "--quiet",
    ]


def test_resume_after_kill_9_loses_and_duplicates_nothing(tmp_path):
    out = tmp_path / "k.h5"
    n = 14
    for wait_for in (2, 6):  # kill twice, at different moments
        proc = subprocess.Popen(
            _cli(out, n), start_new_session=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
        )
        t0 = time.time()
        while time.time() - t0 < 240 and (
            not os.path.isdir(str(out) + ".parts") or len(done_indices(str(out))) < wait_for
        ):
            time.sleep(0.05)
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
        assert len(done_indices(str(out))) < n  # really interrupted
    r = subprocess.run(_cli(out, n), capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    rows, rejected, _ = read_rows(str(out))
    idx = [x["index"] for x in rows] + [x["index"] for x in rejected]
    assert sorted(idx) == list(range(n))  # each task exactly once
    assert not os.path.exists(str(out) + ".parts")
    assert not [f for f in os.listdir(tmp_path) if f.endswith(".tmp")]


def test_ray_backend_gives_the_same_records(generated, tmp_path):
    pytest.importorskip("ray")
    out, _ = generated
    ray_out = tmp_path / "ray.h5"
    generate(SampleSpec("mixed", 3, seed=7), str(ray_out), GenerateConfig(workers=2, backend="ray"), progress=False)
    a = {r["index"]: r for r in read_rows(str(out))[0]}
    b = {r["index"]: r for r in read_rows(str(ray_out))[0]}
    assert b and set(b) <= set(a)
    for i in b:
        np.testing.assert_array_equal(a[i]["trajectory"], b[i]["trajectory"])
        assert a[i]["problem_json"] == b[i]["problem_json"]


def test_merge_partial_then_resume(tmp_path):
    from elmp.data.generate import merge_partial

    out = tmp_path / "m.h5"
    spec = SampleSpec("bin", 4, seed=9)
    cfg = GenerateConfig(workers=1, shard_size=1)
    generate(spec, str(out), cfg, progress=False, max_tasks=2)
    assert not out.exists() and len(done_indices(str(out))) == 2
    n_ok, n_rej = merge_partial(str(out), cfg)
    assert n_ok + n_rej == 2 and out.exists() and not os.path.exists(str(out) + ".parts")
    s = generate(spec, str(out), cfg, progress=False)
    assert s.skipped == 2 and s.done == 2
    rows, rej, _ = read_rows(str(out))
    assert sorted([r["index"] for r in rows] + [r["index"] for r in rej]) == [0, 1, 2, 3]


def test_a_second_writer_is_refused_and_the_first_completes(tmp_path, capsys):
    """Two generate-data runs on one --out: the second is refused at once with a clear message
    (they used to plan everything twice and race to consolidate); the first's file is whole."""
    from elmp.cli import main
    from elmp.data.generate import writer_lock

    out = tmp_path / "d.h5"
    with writer_lock(str(out)):  # a run in progress
        argv = ["generate-data", "--env", "tabletop", "--n", "2", "--seed", "31", "--out", str(out), "--quiet"]
        assert main(argv) == 2
        err = capsys.readouterr().err
        assert "another process is writing" in err and "--out" in err and err.count("\n") == 1
        assert not out.exists()
    assert main(argv) == 0  # the lock is released with its holder
    import h5py

    with h5py.File(out) as f:
        idx = f["index"][:].tolist() + f["rejected/index"][:].tolist()
    assert sorted(idx) == [0, 1]


def test_consolidate_removes_a_killed_writers_temporary_shard(tmp_path):
    """A writer killed while writing a shard leaves ``shard-….h5.<id>.tmp`` in OUT.parts; the
    resumed run's consolidation must not fail on it (it did: "Directory not empty")."""
    from elmp.data.generate import consolidate

    out = tmp_path / "c.h5"
    parts = tmp_path / "c.h5.parts"
    parts.mkdir()
    (parts / "shard-000001.h5.0123abcd.tmp").write_bytes(b"half a shard")
    consolidate(str(out), {})
    assert not parts.exists() and out.exists()
    assert read_rows(str(out))[0] == []


def test_a_resume_with_other_arguments_is_refused_and_force_new_starts_over(tmp_path):
    """A file made with other problems or seed is never relabelled by a resume (it named the new
    run's env and seed over the old run's problems)."""
    import h5py

    from elmp.data.generate import GenerateConfig, SampleSpec, generate
    from elmp.errors import InputError

    out = str(tmp_path / "ex.h5")
    cfg = GenerateConfig(workers=1, seed=123)
    generate(SampleSpec("tabletop", 2, seed=123), out, cfg, progress=False)
    with pytest.raises(InputError) as e:
        generate(SampleSpec("cubby", 2, seed=999), out, GenerateConfig(workers=1, seed=999), progress=False)
    assert e.value.field == "out" and "'tabletop' on disk, 'cubby' now" in str(e.value)
    assert "--force-new" in str(e.value)
    assert generate(SampleSpec("tabletop", 2, seed=123), out, GenerateConfig(workers=2, seed=123),
                    progress=False).skipped == 2  # the same run, other workers: resumes  # fmt: skip
    s = generate(SampleSpec("cubby", 2, seed=999), out, GenerateConfig(workers=1, seed=999), progress=False,
                 force_new=True)  # fmt: skip
    assert s.skipped == 0
    with h5py.File(out, "r") as f:
        ids = [x.decode() if isinstance(x, bytes) else x for x in f["problem_id"][:]]
    assert all(i.startswith("cubby-999") for i in ids)
