"""The hostile inputs of the verification issue: each one gets a one-line error (exit 2) or the
stated exit status, never a traceback, a hang, a huge allocation, a replaced device or input, or a
file's own word taken for a verdict."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys

import numpy as np
import pytest

from elmp.cli import main, printable


def one_line(capsys) -> str:
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err, err
    return err


@pytest.fixture(scope="module")
def planned(tmp_path_factory):
    """A problem file and a verified, timed trajectory file of it (optimizer on a free scene)."""
    import elmp

    d = tmp_path_factory.mktemp("planned")
    [p] = elmp.sample_problems("tabletop", 1, seed=9000)
    p = type(p).from_dict({**p.to_dict(), "scene": {"obstacles": []}})
    elmp.save_problems([p], d / "p.json")
    t = elmp.plan(p, planner="optimizer")
    assert t.extras["success"], t.extras["status"]
    (d / "t.json").write_text(json.dumps(t.to_dict()))
    return d


# ------------------------------------------------------------------------------------- export
def test_export_needs_the_problem_or_an_explicit_trust(planned, tmp_path, capsys):
    assert main(["export", str(planned / "t.json"), "--format", "csv", "--out", str(tmp_path / "o.csv")]) == 2
    assert "--problems" in one_line(capsys) and not (tmp_path / "o.csv").exists()
    assert main(["export", str(planned / "t.json"), "--problems", str(planned / "p.json"), "--format", "csv",
                 "--out", str(tmp_path / "o.csv")]) == 0  # fmt: skip
    assert "verified again here" in capsys.readouterr().out
    rows = (tmp_path / "o.csv").read_text().splitlines()
    t = json.loads((planned / "t.json").read_text())
    assert len(rows) >= len(t["configurations"]) + 1


def test_export_refuses_a_hand_edited_colliding_path_that_claims_ok(planned, tmp_path, capsys):
    import elmp

    [p] = elmp.load_problems(planned / "p.json")
    t = json.loads((planned / "t.json").read_text())
    # a box right across the path's middle, the file still saying "ok"
    from elmp.robot.compiled import fk_frames
    from elmp.robot.description import default_robot

    robot = default_robot()
    mid = np.asarray(t["configurations"][len(t["configurations"]) // 2])
    c = fk_frames(robot, mid)[0, robot.frame_index("panda_hand"), :3, 3]
    d = p.to_dict()
    d["scene"] = {"obstacles": [{"type": "sphere", "name": "ball", "center": c.tolist(), "radius": 0.05}]}
    elmp.save_problems([type(p).from_dict(d)], tmp_path / "p2.json")
    assert t["status"] == "ok"
    out = tmp_path / "o.yaml"
    assert main(["export", str(planned / "t.json"), "--problems", str(tmp_path / "p2.json"), "--format", "moveit",
                 "--out", str(out)]) == 3  # fmt: skip
    assert "env_collision" in one_line(capsys) and not out.exists()


@pytest.mark.parametrize("edit, field", [
    (lambda t: t.update(time_from_start=t["time_from_start"][:10]), "time_from_start"),
    (lambda t: t["configurations"][3].__setitem__(0, 100.0), "configurations"),
    (lambda t: t.update(time_from_start=[-x for x in t["time_from_start"]]), "time_from_start"),
    (lambda t: t.update(velocities=t["velocities"][:-1]), "velocities"),
])  # fmt: skip
def test_trusted_export_still_checks_arrays_limits_and_times(planned, tmp_path, capsys, edit, field):
    t = json.loads((planned / "t.json").read_text())
    edit(t)
    (tmp_path / "t.json").write_text(json.dumps(t))
    out = tmp_path / "o.csv"
    assert main(["export", str(tmp_path / "t.json"), "--trust-file", "--format", "csv", "--out", str(out)]) == 2
    assert field in one_line(capsys) and not out.exists()


# ------------------------------------------------------------------------------------- outputs
def test_outputs_never_replace_a_fifo_or_an_input(planned, tmp_path, capsys):
    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)
    assert main(["problems", "--env", "cubby", "--n", "1", "--out", str(fifo)]) == 2
    assert "not a regular file" in one_line(capsys)
    assert fifo.is_fifo()
    p = planned / "p.json"
    before = p.read_bytes()
    assert main(["plan", "--problems", str(p), "--planner", "optimizer", "--out", str(p)]) == 2
    assert "is an input" in one_line(capsys)
    link = tmp_path / "link.json"
    link.symlink_to(p)
    assert main(["plan", "--problems", str(p), "--planner", "optimizer", "--out", str(link)]) == 2
    assert "is an input" in one_line(capsys)
    assert p.read_bytes() == before


def test_the_atomic_writer_refuses_what_is_not_a_regular_file(tmp_path):
    """(A FIFO stands for devices and sockets: the same check, and a failing run of this test
    cannot replace the machine's /dev/null.)"""
    from elmp.errors import InputError
    from elmp.files import atomic_write_text

    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)
    with pytest.raises(InputError, match="not a regular file"):
        atomic_write_text(fifo, "x")
    assert fifo.is_fifo()
    link = tmp_path / "link"
    link.symlink_to(fifo)
    with pytest.raises(InputError, match="not a regular file"):
        atomic_write_text(link, "x")
    assert fifo.is_fifo() and link.is_symlink()


# ------------------------------------------------------------------------------------- sizes
def test_sizes_are_bounded_before_allocation(tmp_path, capsys):
    pcd = tmp_path / "big.pcd"
    pcd.write_bytes(b"VERSION .7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 100000000 1 1\nWIDTH 1\nHEIGHT 1\n"
                    b"POINTS 1\nDATA ascii\n0 0 0\n")  # fmt: skip
    npy = tmp_path / "sparse.npy"
    with open(npy, "wb") as f:
        np.lib.format.write_array_header_1_0(f, {"descr": "<f8", "fortran_order": False, "shape": (10**8, 3)})
        f.truncate(f.tell() + 8 * 3 * 10**8)  # sparse: no disk, 2.4 GB if read
    for cloud in (pcd, npy):
        assert main(["plan", "--problems", "x.json", "--scene-cloud", str(cloud), "--out", str(tmp_path / "t")]) == 2
        one_line(capsys)
    from PIL import Image

    png = tmp_path / "huge.png"
    Image.new("I;16", (10000, 10000)).save(png)
    assert main(["depth-cloud", str(png), "--fx", "600", "--fy", "600", "--cx", "320", "--cy", "240",
                 "--out", str(tmp_path / "c.npy")]) == 2  # fmt: skip
    assert "pixels" in one_line(capsys)


@pytest.mark.parametrize("voxel", ["1e-30", "nan", "-1"])
def test_depth_cloud_voxel_is_validated(tmp_path, capsys, voxel):
    depth = tmp_path / "d.npy"
    np.save(depth, np.full((20, 20), 1.0))
    assert main(["depth-cloud", str(depth), "--fx", "20", "--fy", "20", "--cx", "10", "--cy", "10", "--voxel", voxel,
                 "--out", str(tmp_path / "c.npy")]) == 2  # fmt: skip
    assert "--voxel" in one_line(capsys)


# ------------------------------------------------------------------------------------- data
def test_a_dataset_with_one_nan_is_refused(generated, tmp_path, capsys):
    import shutil

    import h5py

    src, _ = generated
    bad = tmp_path / "nan.h5"
    shutil.copy(src, bad)
    with h5py.File(bad, "r+") as f:
        f["trajectories"][0, 3, 2] = np.nan
    assert main(["train-bc", "--data", str(bad), "--out", str(tmp_path / "o.pt"), "--quiet", "--max-steps", "2"]) == 2
    assert "trajectories" in one_line(capsys) and not (tmp_path / "o.pt").exists()


def test_a_tool_far_from_the_hand_is_refused_on_load(planned, tmp_path, capsys):
    d = json.loads((planned / "p.json").read_text())
    d["problems"][0]["tool"] = {"name": "far", "primitives": [{"type": "sphere", "center": [1e6, 0, 0],
                                                               "radius": 0.01}]}  # fmt: skip
    (tmp_path / "p.json").write_text(json.dumps(d))
    assert main(["plan", "--problems", str(tmp_path / "p.json"), "--planner", "rrtconnect",
                 "--out", str(tmp_path / "t.json")]) == 2  # fmt: skip
    assert "from the TCP" in one_line(capsys)


@pytest.mark.parametrize("text", [
    '{"format": "elmp.problems/1", "problems": [{"id": "a", "start": [1' + "0" * 400 + "]}]}",
    '{"format": "elmp.problems/1", "problems": [{"id": "\\ud800"}]}',
    '{"format": "elmp.problems/1", "x": ' + "[" * 5000 + "]" * 5000 + "}",
])  # fmt: skip
def test_strange_json_is_one_line(tmp_path, capsys, text):
    (tmp_path / "p.json").write_text(text)
    assert main(["plan", "--problems", str(tmp_path / "p.json"), "--planner", "rrtconnect",
                 "--out", str(tmp_path / "t.json")]) == 2  # fmt: skip
    one_line(capsys)


# ------------------------------------------------------------------------------------- terminal
def test_control_characters_are_escaped():
    assert printable("a\x1b[31mred\x07") == "a\\x1b[31mred\\x07"
    assert printable("ok\nnext\ttab é") == "ok\nnext\ttab é"
    assert printable("\ud800") == "\\ud800"
    assert printable("abc\u202edef") == "abc\\u202edef"  # a bidirectional override cannot reorder the line


def test_an_interrupt_is_one_line_and_130(monkeypatch, capsys):
    import elmp.cli as cli

    def boom(args):
        raise KeyboardInterrupt

    parser = cli.build_parser
    monkeypatch.setattr(cli, "build_parser", lambda: _with_func(parser(), "robot", boom))
    assert main(["robot"]) == 130
    assert "interrupted" in one_line(capsys)


def _with_func(p, verb, func):
    p._subparsers._group_actions[0].choices[verb].set_defaults(func=func)
    return p


def test_sigterm_ends_a_running_verb_with_143(tmp_path):
    code = ("import time, elmp.cli as c\n"
            "def slow(args):\n    time.sleep(30)\n"
            "p = c.build_parser\n"
            "def bp():\n    q = p()\n    q._subparsers._group_actions[0].choices['robot'].set_defaults(func=slow)\n"
            "    return q\n"
            "c.build_parser = bp\nimport sys; sys.exit(c.main(['robot']))\n")  # fmt: skip
    proc = subprocess.Popen([sys.executable, "-c", code], stderr=subprocess.PIPE, text=True)
    import time

    time.sleep(3.0)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=30)
    assert proc.returncode == 143 and "terminated" in err and "Traceback" not in err


def test_view_without_problems_draws_no_verdict(planned):
    from elmp.viz.scene_data import load_trajectories
    from elmp.viz.viewer import reverified

    [t] = load_trajectories(planned / "t.json")
    [bare] = reverified([t], None)
    assert "status" not in bare.extras and "success" not in bare.extras
