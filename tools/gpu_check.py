"""The GPU path, run where a GPU is: TensorRT engines built, both experts benchmarked on
TensorRT, CUDA and the CPU in the same run, and a simulated flight on TensorRT.

    python3 -m tools.gpu_check --out DIR [--frames 60] [--pairs 6] [--sim-s 60]

For a Jetson (JetPack 5.1, onnxruntime-gpu from NVIDIA's wheel: see deploy/README.md) or
any machine whose onnxruntime has the TensorRT or CUDA execution provider. One prepared
run, every step's output in DIR (``engines.txt``, ``bench-tensorrt.json``,
``bench-cuda.json``, ``bench-cpu.json``, ``sim-tensorrt.txt``, ``summary.txt``), and the
summary printed:

1. the device (``nvidia-smi -L``), onnxruntime's version and providers;
2. ``onboard engines build`` (FP16, ``[detector] tensorrt_fp16``) into ``DIR/trt``, each
   input's build time;
3. ``onboard bench --frames N --pairs P --json`` with the providers set to TensorRT, then
   CUDA, then the CPU alone — the same frames, one after another in this run — and each
   expert's FPS and the paired BEV/baseline speedup with its interval, and each
   provider's FPS over the CPU's;
4. ``onboard sim --duration S`` on TensorRT (the engines of step 2): frames, FPS, the
   expert share and recall/precision against the world's truth.

Where this onnxruntime has neither the TensorRT nor the CUDA provider (the pip wheel: CPU
only) it says so in one line and exits 2 before doing anything. INT8 engines are not
built: the bundled INT8 twins (``[detector] precision = "int8"``) are made for the CPU,
with unsigned activations and zero points, which TensorRT's explicit quantization does
not take (the model card). Prints figures; asserts nothing.
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import time
from pathlib import Path
from typing import Any, Dict, List, Optional, Sequence

#: The runs of step 3: a name and the providers, best first.
PROVIDERS = {
    "tensorrt": ("TensorrtExecutionProvider", "CPUExecutionProvider"),
    "cuda": ("CUDAExecutionProvider", "CPUExecutionProvider"),
    "cpu": ("CPUExecutionProvider",),
}


def available_providers() -> List[str]:
    import onnxruntime  # lazy: --help works without it

    return list(onnxruntime.get_available_providers())


def config_text(providers: Sequence[str], engine_dir: Path) -> str:
    """A configuration with these providers (TensorRT's engines in ``engine_dir``)."""
    listed = ", ".join(f'"{p}"' for p in providers)
    return (
        "[detector]\n"
        f"providers = [{listed}]\n"
        "tensorrt_fp16 = true\n"
        f'engine_cache_dir = "{engine_dir}"\n'
        "[recorder]\nenabled = false\n"
    )


def onboard(arguments: Sequence[str], log: Path, timeout_s: float) -> subprocess.CompletedProcess:
    """``python -m onboard ARGUMENTS``, its output kept in ``log`` as well."""
    done = subprocess.run(
        [sys.executable, "-m", "onboard", *arguments],
        capture_output=True,
        text=True,
        timeout=timeout_s,
        check=False,
    )
    log.write_text(done.stdout + done.stderr, encoding="utf-8")
    return done


def bench_line(name: str, report: Dict[str, Any], cpu: Optional[Dict[str, Any]]) -> str:
    adaptive, baseline = report["adaptive"], report["baseline"]
    speedup = report["speedup_paired"]
    line = (
        f"  {name:<9} {adaptive['provider']:<28} bev {adaptive['fps']:7.1f} fps, baseline "
        f"{baseline['fps']:6.1f} fps; BEV/baseline paired median {speedup['median']:.2f}x "
        f"[{speedup['low']:.2f}x, {speedup['high']:.2f}x] over {speedup['pairs']} pairs"
    )
    if cpu is not None and name != "cpu":
        line += (
            f"; over the CPU: bev {adaptive['fps'] / cpu['adaptive']['fps']:.1f}x, baseline "
            f"{baseline['fps'] / cpu['baseline']['fps']:.1f}x"
        )
    return line


def main(argv: Sequence[str]) -> int:
    parser = argparse.ArgumentParser(prog="gpu_check", description=__doc__.split("\n")[0])
    parser.add_argument("--out", type=Path, required=True, help="where every output goes")
    parser.add_argument("--frames", type=int, default=60)
    parser.add_argument("--pairs", type=int, default=6)
    parser.add_argument("--sim-s", type=float, default=60.0)
    args = parser.parse_args(argv)
    providers = available_providers()
    if not {"TensorrtExecutionProvider", "CUDAExecutionProvider"} & set(providers):
        print(
            f"gpu_check: this onnxruntime has neither the TensorRT nor the CUDA provider "
            f"({', '.join(providers)}): install onnxruntime-gpu (on a Jetson, NVIDIA's wheel "
            "for JetPack 5.1: deploy/README.md)",
            file=sys.stderr,
        )
        return 2
    out = args.out
    out.mkdir(parents=True, exist_ok=True)
    summary: List[str] = []
    smi = shutil.which("nvidia-smi")
    device = (
        subprocess.run([smi, "-L"], capture_output=True, text=True, check=False).stdout.strip()
        if smi
        else "no nvidia-smi (a Jetson: see tegrastats)"
    )
    import onnxruntime  # lazy: as available_providers

    summary.append(f"gpu_check {time.strftime('%Y-%m-%d %H:%M:%S')}: {device}")
    summary.append(f"  onnxruntime {onnxruntime.__version__}: {', '.join(providers)}")
    configs: Dict[str, Path] = {}
    for name, chosen in PROVIDERS.items():
        if name != "cpu" and chosen[0] not in providers:
            summary.append(f"  {name}: not in this onnxruntime, left out")
            continue
        configs[name] = out / f"{name}.toml"
        configs[name].write_text(config_text(chosen, out / "trt"), encoding="utf-8")
    if "tensorrt" in configs:
        started = time.monotonic()
        built = onboard(
            ["engines", "build", "--config", str(configs["tensorrt"])], out / "engines.txt", 3600
        )
        summary.append(
            f"  engines build (FP16): exit {built.returncode} in {time.monotonic() - started:.0f} s"
            f" ({len(built.stdout.splitlines())} lines in engines.txt)"
        )
    reports: Dict[str, Dict[str, Any]] = {}
    for name, config in configs.items():
        done = onboard(
            ["bench", "--frames", str(args.frames), "--pairs", str(args.pairs), "--json",
             "--config", str(config)],
            out / f"bench-{name}.json",
            3600,
        )  # fmt: skip
        if done.returncode == 0:
            reports[name] = json.loads(done.stdout.splitlines()[-1])
        else:
            summary.append(f"  bench on {name}: exit {done.returncode} (see bench-{name}.json)")
    for name, report in reports.items():
        summary.append(bench_line(name, report, reports.get("cpu")))
    if "tensorrt" in configs:
        done = onboard(
            ["sim", "--duration", f"{args.sim_s:g}", "--config", str(configs["tensorrt"])],
            out / "sim-tensorrt.txt",
            args.sim_s + 900,
        )
        tail = [line for line in done.stdout.splitlines() if line.strip()][-6:]
        summary.append(f"  sim on TensorRT, {args.sim_s:g} s: exit {done.returncode}")
        summary.extend(f"    {line}" for line in tail)
    summary.append("  INT8: not built (the INT8 experts are issue 37's item 2)")
    text = "\n".join(summary)
    (out / "summary.txt").write_text(text + "\n", encoding="utf-8")
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
