"""The transfer study end to end at toy size: both arms see the same problems, every stage
resumes, the curve has a point per budget and arm."""

import dataclasses
import json
import os

import pytest

from elmp.policy.checkpoint import fresh_checkpoint, load_checkpoint
from elmp.policy.presets import get_preset
from elmp.training.transfer import TransferConfig, run_transfer, stream_problems


@pytest.fixture(params=["elmp", "local"])
def pre(tmp_path, request):
    import torch

    p = get_preset("cpu")
    path = tmp_path / "pre.pt"
    net = dataclasses.replace(p.network(request.param), goal_q=True)  # both arms must keep the kind
    ck = fresh_checkpoint(net, p.observation)
    ck["stage"] = "bc"
    torch.save(ck, path)
    return str(path)


def test_transfer_runs_and_resumes(tmp_path, pre):
    out = tmp_path / "t"
    cfg = TransferConfig(checkpoint=pre, env="cabinet", out=str(out), budgets=(4, 2), batch_size=2, horizon=2,
                         bc_epochs=0.05, planner_time_limit=1.0, n_eval=2, eval_steps=3, eval_batch_size=2,
                         threads=1, progress=False)  # fmt: skip
    assert cfg.budgets == (2, 4)
    problems = stream_problems(cfg)
    from elmp.problems.seeds import APG_BASE, family_seed

    first = f"cabinet-{family_seed('cabinet', APG_BASE)}-"  # APG's problems of the family, from its own seed
    assert len(problems) == 4 and all(p.env == "cabinet" and p.id.startswith(first) for p in problems)
    logs = []
    curve = run_transfer(cfg, log=logs.append)
    assert curve["planners"] == ["network", "policy"] and curve["n_eval"] == 2
    for pl in curve["planners"]:
        assert set(curve["apg"][pl]) == {"2", "4"}
        assert set(curve["bc"][pl]) <= {"2", "4"} and curve["bc"][pl], logs  # at least one budget has expert data
        for n, pair in curve["paired"][pl].items():  # APG and BC paired on the same held-out problems
            assert n in curve["bc"][pl] and pair["success"]["n"] == 2 and 0.0 <= pair["success"]["p_value"] <= 1.0
            assert pair["success"]["a"] == curve["apg"][pl][n]["success_rate"]
    for n in ("2", "4"):
        ck = load_checkpoint(str(out / f"apg-{n}.pt"))
        assert ck["stage"] == "apg" and ck["step"] == int(n) // 2
    for n in curve["bc"]["network"]:
        ck = load_checkpoint(str(out / f"bc-{n}.pt"))
        assert ck["data"]["limit"] == int(n) and ck["data"]["trajectories"] <= int(n)
        assert ck["network"]["goal_q"] and ck["network"]["kind"] == load_checkpoint(pre)["network"]["kind"]
    assert (out / "curve.png").stat().st_size > 0
    doc = json.loads((out / "curve.json").read_text())
    assert doc["format"] == "elmp.transfer/2" and 0.0 <= doc["pre"]["policy"]["success_rate"] <= 1.0
    net = json.loads((out / "metrics-pre-network.json").read_text())
    assert net["planner"] == "network" and (out / "metrics-pre-network.records.jsonl").stat().st_size > 0
    mtimes = {f: os.path.getmtime(out / f) for f in os.listdir(out) if f.endswith(".pt")}
    logs.clear()
    run_transfer(cfg, log=logs.append)  # everything on disk: nothing retrained or re-evaluated
    assert logs == [] and mtimes == {f: os.path.getmtime(out / f) for f in mtimes}


def test_transfer_bad_config(tmp_path, pre):
    from elmp.errors import InputError

    with pytest.raises(InputError, match="env"):
        TransferConfig(checkpoint=pre, env="kitchen", out=str(tmp_path))
    with pytest.raises(InputError, match="budgets"):
        TransferConfig(checkpoint=pre, env="bin", out=str(tmp_path), budgets=(0,))
    with pytest.raises(InputError, match="target loss form"):
        TransferConfig(checkpoint=pre, env="bin", out=str(tmp_path), apg_target_form="cubic")
    with pytest.raises(InputError, match="planners"):
        TransferConfig(checkpoint=pre, env="bin", out=str(tmp_path), planners=("rrtconnect",))
    with pytest.raises(InputError, match="checkpoint"):
        TransferConfig(checkpoint=str(tmp_path / "none.pt"), env="bin", out=str(tmp_path))


def test_transfer_apg_passes(tmp_path):
    """With several passes each budget's APG run is its own, from the pre-trained checkpoint,
    cycling over exactly the budget's first problems for passes × N / batch iterations."""
    import torch

    from elmp.problems.io import load_problems

    p = get_preset("cpu")
    pre = tmp_path / "pre.pt"
    ck = fresh_checkpoint(dataclasses.replace(p.network("local"), goal_q=True), p.observation)
    ck["stage"] = "bc"
    torch.save(ck, pre)
    out = tmp_path / "t"
    cfg = TransferConfig(checkpoint=str(pre), env="bin", out=str(out), budgets=(2, 4), batch_size=2, horizon=2,
                         apg_passes=2, bc_epochs=0.05, planner_time_limit=1.0, n_eval=1, eval_steps=2,
                         eval_batch_size=1, planners=("network",), threads=1, progress=False)  # fmt: skip
    logs = []
    run_transfer(cfg, log=logs.append)
    stream = [q.id for q in stream_problems(cfg)]
    for n in (2, 4):
        ck = load_checkpoint(str(out / f"apg-{n}.pt"))
        assert ck["stage"] == "apg" and ck["step"] == n  # 2 passes × n problems / batch 2
        assert [q.id for q in load_problems(str(out / f"problems-{n}.json")).problems] == stream[:n]
    assert not (out / "apg.pt").exists() and any("2 passes" in line for line in logs)
    from elmp.errors import InputError

    with pytest.raises(InputError, match="apg_passes"):
        TransferConfig(checkpoint=str(pre), env="bin", out=str(tmp_path), apg_passes=0)
