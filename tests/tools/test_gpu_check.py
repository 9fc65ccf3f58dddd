"""tools/gpu_check where no GPU provider is (this machine's onnxruntime: the CPU alone): it
says so in one line and exits 2 before writing anything; its configurations name the
providers it benchmarks."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from onboard.config import load_config
from tests.helpers import ROOT
from tools import gpu_check


def test_without_a_gpu_provider_it_says_so_and_does_nothing(tmp_path: Path) -> None:
    if {"TensorrtExecutionProvider", "CUDAExecutionProvider"} & set(
        gpu_check.available_providers()
    ):
        pytest.skip("this onnxruntime has a GPU provider: the check runs for real there")
    out = tmp_path / "out"
    done = subprocess.run(
        [sys.executable, "-m", "tools.gpu_check", "--out", str(out)],
        cwd=str(ROOT), capture_output=True, text=True, timeout=120, check=False,
    )  # fmt: skip
    assert done.returncode == 2
    assert done.stdout == ""
    assert len(done.stderr.splitlines()) == 1
    assert "neither the TensorRT nor the CUDA provider" in done.stderr
    assert not out.exists()


def test_each_runs_configuration_loads_with_its_providers(tmp_path: Path) -> None:
    for name, providers in gpu_check.PROVIDERS.items():
        path = tmp_path / f"{name}.toml"
        path.write_text(gpu_check.config_text(providers, tmp_path / "trt"), encoding="utf-8")
        config = load_config(path)
        assert config.detector.providers == providers
        assert config.detector.engine_cache_dir == str(tmp_path / "trt")
        assert config.detector.tensorrt_fp16
