"""The accelerator check script's checks, run on CPU (the script is made for a GPU machine lent for minutes)."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest
import torch

SCRIPT = Path(__file__).resolve().parents[1] / "benchmarks" / "device_check.py"


@pytest.fixture()
def device_check():
    spec = importlib.util.spec_from_file_location("device_check", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    module.RESULTS.clear()
    return module


def test_norm_check_passes_for_domadapts_norm_and_catches_the_stock_batch1_bug(device_check, monkeypatch):
    device_check.check_norm(torch.device("cpu"))
    assert [ok for _, ok, _ in device_check.RESULTS] == [True]
    # PyTorch's own instance norm returns a wrong input gradient at batch 1 for a channels-last gradient on CPU.
    monkeypatch.setattr(device_check, "InstanceNorm2d", torch.nn.InstanceNorm2d)
    device_check.check_norm(torch.device("cpu"))
    assert device_check.RESULTS[-1][1] is False


def test_norms_check_passes_and_catches_a_wrong_norm_gradient(device_check, monkeypatch):
    from domadapt.nets import residual

    device_check.check_lean_blocks(torch.device("cpu"))
    assert [ok for _, ok, _ in device_check.RESULTS] == [True], device_check.RESULTS
    assert "fp32" in device_check.RESULTS[0][2] and "bfloat16" in device_check.RESULTS[0][2]
    real = residual._norm_backward
    monkeypatch.setattr(residual, "_norm_backward", lambda g, y, s, eps: real(g, y, s, eps).mul_(1.01))
    device_check.check_lean_blocks(torch.device("cpu"))
    assert device_check.RESULTS[-1][1] is False


def test_precision_check_runs_the_trainer_and_compares_the_first_step(device_check, tmp_path):
    device_check.check_precisions(torch.device("cpu"), tmp_path)
    names = [name for name, _, _ in device_check.RESULTS]
    assert names == ["precision:fp32", "precision:bf16"]
    assert all(ok for _, ok, _ in device_check.RESULTS), device_check.RESULTS
    assert (tmp_path / "bf16_channels_last" / "checkpoints" / "last.pt").exists()


def test_fdn_check_trains_three_domains_on_the_fast_path_and_compares_the_first_step(device_check, tmp_path):
    device_check.check_fdn(torch.device("cpu"), tmp_path)
    assert [name for name, _, _ in device_check.RESULTS] == ["fdn"]
    assert device_check.RESULTS[0][1], device_check.RESULTS
    assert (tmp_path / "fdn_fast" / "checkpoints" / "last.pt").exists()
