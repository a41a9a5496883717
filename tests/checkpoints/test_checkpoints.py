"""The shipped model and the shipping step: inference-only, provenance kept, size bounded."""

import os

import pytest
import torch

from elmp.checkpoints import default_checkpoint, describe, shipped_path
from elmp.errors import InputError
from elmp.policy.checkpoint import fresh_checkpoint, lineage, load_checkpoint, load_policy, ship_checkpoint
from elmp.policy.presets import get_preset


def test_the_default_model_ships_and_restores():
    path = default_checkpoint()
    assert os.path.getsize(path) <= 30 * 2**20
    ck = load_checkpoint(path)
    assert ck["stage"] in ("bc", "apg") and "optimizer" not in ck and "rng" not in ck
    assert ck["provenance"]["lineage"], "the shipped model must name how it was trained"
    net = load_policy(ck).net
    assert sum(p.numel() for p in net.parameters()) > 0
    assert "stage" in describe(path)


def _trained(tmp_path, stage="bc"):
    p = get_preset("cpu")
    ck = fresh_checkpoint(p.network("elmp"), p.observation)
    ck.update(stage=stage, step=7, optimizer={"state": {}, "param_groups": []}, rng=torch.get_rng_state(),
              config={"command": "elmp train-bc --data d.h5 --out x.pt"}, data={"trajectories": 3})  # fmt: skip
    return ck


def test_ship_drops_training_state_and_keeps_the_lineage(tmp_path):
    bc = _trained(tmp_path)
    apg = dict(_trained(tmp_path, "apg"), config={"command": "elmp finetune --checkpoint x.pt"},
               init={"stage": "bc", "step": 7, "config": bc["config"], "data": bc["data"], "init": None})  # fmt: skip
    out = tmp_path / "ship.pt"
    ship_checkpoint(apg, str(out), note="unit test")
    ck = load_checkpoint(str(out))
    assert "optimizer" not in ck and "rng" not in ck
    assert [s["stage"] for s in ck["provenance"]["lineage"]] == ["bc", "apg"]
    assert ck["provenance"]["lineage"][0]["command"].startswith("elmp train-bc")
    assert ck["provenance"]["note"] == "unit test"
    assert lineage(ck)[-1]["command"] == "elmp finetune --checkpoint x.pt"
    net = load_policy(ck).net  # still a usable policy
    assert not net.training


def test_ship_refuses_untrained_and_oversized(tmp_path):
    p = get_preset("cpu")
    with pytest.raises(InputError, match="stage"):
        ship_checkpoint(fresh_checkpoint(p.network("elmp"), p.observation), str(tmp_path / "a.pt"))
    with pytest.raises(InputError, match="MB"):
        ship_checkpoint(_trained(tmp_path), str(tmp_path / "b.pt"), max_mb=0.01)
    assert not (tmp_path / "b.pt").exists()


def test_missing_default_model_is_a_clear_error(monkeypatch, tmp_path):
    import elmp.checkpoints as cks

    monkeypatch.setattr(cks, "shipped_path", lambda name=cks.DEFAULT: str(tmp_path / "none.pt"))
    with pytest.raises(InputError, match="checkpoint"):
        cks.default_checkpoint()
    assert shipped_path().endswith("elmp-cpu.pt")


def test_python_dash_m_describes_the_shipped_model():
    import subprocess
    import sys

    out = subprocess.run([sys.executable, "-m", "elmp.checkpoints"], capture_output=True, text=True, check=True)
    assert "stage" in out.stdout and "elmp-cpu.pt" in out.stdout
