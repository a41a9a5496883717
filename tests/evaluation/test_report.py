"""elmp report: Tables I–III and per-environment breakdowns in Markdown, PNG plots, bad input."""

from __future__ import annotations

import json

import numpy as np
import pytest

from elmp.cli import main
from elmp.evaluation.report import average_success, load_metrics
from elmp.evaluation.runner import Evaluation, metrics_document, write_metrics
from elmp.types import Trajectory
from elmp.verification.record import TrajectoryRecord

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def rec(env, i, success, hard=False, tool=False, env_col=False, t=0.5, cs=0.5):
    return TrajectoryRecord(
        problem_id=f"{env}-9000-{i:06d}", env=env, hard=hard, planner="x", n_waypoints=50,
        position_error_m=0.005 if success else 0.03, orientation_error_deg=3.0 if success else 20.0,
        env_collision=env_col or tool, tool_collision=tool, sparc_joint=-2.0, sparc_ee=-2.0, smooth=True,
        success=success, ee_path_length_m=0.8 if success else None, joint_path_length_rad=4.0 if success else None,
        solution_time_s=t, cold_start_time_s=cs,
    )  # fmt: skip


def document(name, kind, records, config=None):
    trajs = [Trajectory(r.problem_id, np.zeros((1, 7)), extras={"reason": "ok" if r.success else "x"}) for r in records]
    ev = Evaluation(records, trajs, name, kind, config or {}, {"n": len(records), "problems_per_s": 2.0})
    return metrics_document(ev, "p.json", 0)


@pytest.fixture
def metrics_files(tmp_path):
    # optimizer: tabletop 3/4, cubby 1/2, and hard problems with tool collisions
    opt = [rec("tabletop", i, i < 3) for i in range(4)] + [rec("cubby", i, i < 1) for i in range(2)]
    opt += [rec("dresser", i, False, hard=True, tool=i < 2) for i in range(4)]
    pol = [rec("tabletop", i, True, t=0.2, cs=0.008) for i in range(2)]
    pol += [rec("cubby", 0, False, env_col=True, cs=0.008)]
    paths = [tmp_path / "opt.json", tmp_path / "pol.json"]
    write_metrics(str(paths[0]), document("optimizer", "global", opt))
    write_metrics(str(paths[1]), document("elmp-apg", "reactive", pol, {"network_kind": "elmp"}))
    return paths


def test_report_tables_and_plots(metrics_files, tmp_path, capsys):
    out = tmp_path / "rep"
    assert main(["report", *map(str, metrics_files), "--out", str(out)]) == 0
    assert "report.md" in capsys.readouterr().out
    md = (out / "report.md").read_text()
    for title in ("Table I", "Table II", "Table III", "Per-environment breakdown", "### tabletop", "### cubby"):
        assert title in md
    lines = md.splitlines()

    def row(table_title, method):
        start = next(i for i, line in enumerate(lines) if line.startswith(f"## {table_title}"))
        for line in lines[start + 1 :]:
            if line.startswith("## "):
                break
            if line.startswith(f"| {method} |"):
                return [c.strip() for c in line.strip("|").split("|")]
        raise AssertionError(f"no row {method} in {table_title}")

    # Table I: n, success %, env col %, self col %, smooth %, pos 1 cm %, …
    r = row("Table I", "optimizer")
    assert r[1] == "10" and r[3] == "20.0"  # 4 successes of 10; 2 tool collisions of 10 runs
    assert r[2] == "40.0 [16.8–68.7]"  # with its 95 % Wilson interval (binomtest(4, 10).proportion_ci)
    assert r[-2:] == ["0.80", "4.00"]  # path lengths over the successful runs
    # Table II: per-env success (tabletop, cubby, dresser), average of the envs, times, type
    r = row("Table II", "optimizer")
    assert r[1] == "Optimization" and r[2:5] == ["75.0", "50.0", "0.0"]
    assert r[5] == f"{100 * (0.75 + 0.5 + 0.0) / 3:.1f}"
    r = row("Table II", "elmp-apg")
    assert r[1] == "Neural" and r[2:5] == ["100.0", "0.0", "–"] and r[-1] == "8.0 ms"
    head = next(line for line in lines if line.startswith("| Method | Type |"))
    assert "Sol. median | Sol. p95 | Sol. mean | CS mean" in head  # medians beside the means, each labelled
    # the same tables in LaTeX, escaped
    tex = (out / "tables.tex").read_text()
    assert tex.count(r"\begin{tabular}") == 2 and r"Success \% [95 \% CI]" in tex and "40.0 [16.8--68.7]" in tex
    assert r"elmp-apg" in tex and "Sol. median" in tex
    # Table III: only the optimizer has standard and hard problems
    r = row("Table III", "optimizer")
    assert r[1:3] == ["0.0", "50.0"]
    with pytest.raises(AssertionError):
        row("Table III", "elmp-apg")
    for png in ("success_by_env.png", "collisions.png", "times.png", "tool_collisions.png"):
        data = (out / png).read_bytes()
        assert data.startswith(PNG_MAGIC) and len(data) > 2000
        assert f"]({png})" in md


def test_table_iii_merges_standard_and_hard_files_of_one_method(tmp_path):
    std = tmp_path / "std.json"
    hard = tmp_path / "hard.json"
    standard = [rec("tabletop", i, True, tool=i == 0) for i in range(4)]
    write_metrics(str(std), document("mpc", "reactive", standard))
    write_metrics(str(hard), document("mpc", "reactive", [rec("tabletop", i, False, True, True) for i in range(2)]))
    out = tmp_path / "rep"
    assert main(["report", str(std), str(hard), "--out", str(out), "--no-plots"]) == 0
    md = (out / "report.md").read_text()
    assert "| mpc | 25.0 | 100.0 |" in md
    assert "| mpc [std] |" in md and "| mpc [hard] |" in md  # same method, two rows in Tables I/II
    assert not list(out.glob("*.png"))


def test_table_iii_with_labels_keeps_two_networks_of_one_planner_name_apart(tmp_path):
    files = {}
    for net, tool_std, tool_hard in (("pc", 0, 1), ("box", 2, 2)):
        for kind, n_tool in (("std", tool_std), ("hard", tool_hard)):
            recs = [rec("tabletop", i, False, hard=kind == "hard", tool=i < n_tool) for i in range(4)]
            files[net, kind] = tmp_path / f"{net}-{kind}.json"
            write_metrics(str(files[net, kind]), document("elmp-apg", "neural", recs))
    out = tmp_path / "rep"
    order = [("pc", "std"), ("pc", "hard"), ("box", "std"), ("box", "hard")]
    args = ["report", *(str(files[k]) for k in order), "--labels", "pc", "pc", "box", "box"]
    assert main([*args, "--out", str(out), "--no-plots"]) == 0
    md = (out / "report.md").read_text()
    assert "| pc | 0.0 | 25.0 |" in md and "| box | 50.0 | 50.0 |" in md
    assert "| pc [pc-std] |" in md and "| box [box-hard] |" in md  # Tables I/II: a row per file
    # without labels the two networks are one planner, "elmp-apg": the first files win
    assert main(["report", *(str(files[k]) for k in order), "--out", str(out), "--no-plots"]) == 0
    md = (out / "report.md").read_text()
    assert "| elmp-apg | 0.0 | 25.0 |" in md and "| box" not in md


def test_average_success_is_the_mean_over_environments():
    d = {"success_rate": 0.9, "by_env": {"a": {"success_rate": 1.0}, "b": {"success_rate": 0.5}}}
    assert average_success(d, ["a", "b"]) == 0.75
    assert average_success({"success_rate": 0.9}, ["a"]) == 0.9


def test_bad_metrics_files_exit_2(metrics_files, tmp_path, capsys):
    out = tmp_path / "rep"
    assert main(["report", str(tmp_path / "none.json"), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "metrics" in err and "none.json" in err and err.count("\n") == 1
    d = json.loads(metrics_files[0].read_text())
    del d["by_env"]["cubby"]["smooth_rate"]
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(d))
    assert main(["report", str(bad), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "by_env.cubby.smooth_rate" in err and err.count("\n") == 1
    with pytest.raises(Exception, match="labels"):
        from elmp.evaluation.report import write_report

        write_report([str(metrics_files[0])], str(out), labels=["a", "b"])
    assert load_metrics(str(metrics_files[1]))["planner"] == "elmp-apg"


def test_files_of_different_sizes_are_flagged(metrics_files, tmp_path, capsys):
    """10 problems beside 3: the report and the command say so (they looked alike)."""
    out = tmp_path / "rep"
    assert main(["report", *map(str, metrics_files), "--out", str(out)]) == 0
    err = capsys.readouterr().err
    assert "different numbers of problems" in err and "opt.json: 10" in err and "pol.json: 3" in err
    assert "> **Warning:** the inputs hold different numbers of problems" in (out / "report.md").read_text()
    assert (out / "success_by_env.png").stat().st_size > 0  # drawn with error bars and value labels


def test_plots_of_rates_at_the_edge_of_their_intervals(tmp_path):
    """Every problem a success: the interval's upper end equals the rate up to rounding, which must
    not turn into a negative error bar (it stopped `elmp report` on a 100 % method)."""
    path = tmp_path / "all.json"
    write_metrics(str(path), document("hybrid", "global", [rec("tabletop", i, True) for i in range(300)]))
    d = json.loads(path.read_text())
    d["ci95"]["env_collision_rate"] = [1e-17, 0.0123]  # a lower end a hair above the 0 % rate
    d["by_env"]["tabletop"]["ci95"]["success_rate"] = [0.987, 1.0 - 1e-16]
    path.write_text(json.dumps(d))
    assert main(["report", str(path), "--out", str(tmp_path / "rep")]) == 0
    assert (tmp_path / "rep" / "success_by_env.png").stat().st_size > 2000
