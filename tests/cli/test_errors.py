"""Broken input reaches the user as exit status 2 and one line naming the file or field — never a
traceback — and bad output paths are refused before any work starts."""

from __future__ import annotations

import argparse

import pytest
import torch

from elmp.cli import main


def one_line(capsys) -> str:
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err, err
    return err


def test_expert_data_that_is_a_folder_not_hdf5_or_truncated(tmp_path, capsys):
    junk = tmp_path / "junk.h5"
    junk.write_bytes(b"\x89not hdf5" * 100)
    for data in (tmp_path, junk):
        assert main(["train-bc", "--data", str(data), "--out", str(tmp_path / "o.pt"), "--quiet"]) == 2
        assert "data:" in one_line(capsys)


@pytest.mark.parametrize("verb", ["problems", "plan", "deploy"])
def test_output_paths_are_refused_before_the_work(tmp_path, capsys, verb):
    afile = tmp_path / "afile"
    afile.write_text("x")
    flag, bad = {"problems": ("--out", tmp_path), "plan": ("--out", afile / "t.json"),
                 "deploy": ("--json", tmp_path)}[verb]  # fmt: skip
    argv = {"problems": ["problems", "--env", "cubby", "--n", "1"],
            "plan": ["plan", "--problems", "missing.json", "--planner", "optimizer"],
            "deploy": ["deploy", "--problems", "missing.json", "--checkpoint", "missing.pt"]}[verb]  # fmt: skip
    assert main([*argv, flag, str(bad)]) == 2
    err = one_line(capsys)
    assert flag in err and "missing.json" not in err  # the output was checked first


def test_a_checkpoint_with_pickled_objects_is_refused_in_one_line(tmp_path, capsys):
    evil = tmp_path / "evil.pt"
    torch.save({"format": "elmp.checkpoint/1", "x": argparse.Namespace(a=1)}, evil)
    assert main(["ship", "--checkpoint", str(evil), "--out", str(tmp_path / "s.pt")]) == 2
    err = one_line(capsys)
    assert "could run code" in err and "weights_only" not in err  # never advise loading it unsafely


def test_viewer_port_out_of_range(tmp_path, capsys):
    assert main(["view", "--problems", "missing.json", "--port", "70000"]) == 2
    assert "port" in one_line(capsys)


def test_plan_index_out_of_range_names_the_flag(tmp_path, capsys):
    from elmp.problems.io import save_problems
    from elmp.problems.sampling import sample_problems

    path = tmp_path / "p.json"
    save_problems(sample_problems("tabletop", 2, seed=1), path)
    assert main(["plan", "--problems", str(path), "--index", "2", "--out", str(tmp_path / "t.json"), "--quiet"]) == 2
    err = one_line(capsys)
    assert "--index" in err and "holds 2 problems" in err
    assert not (tmp_path / "t.json").exists()
