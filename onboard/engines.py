"""TensorRT engines before take-off: build them (the warm-up of every input, with each
expert's explicit profile), record them in the cache's manifest, and say which are
missing or stale.

The same warm-up builds them whether ``onboard engines build`` runs it on the
ground or the service does before READY=1 (then its STATUS= line says so):
:func:`warm_up_and_record`. The manifest's logic is :mod:`onboard.core.engines`.
"""

from __future__ import annotations

import datetime
import os
from pathlib import Path
from typing import Callable, Dict, List, Optional, Sequence, Tuple

import onnxruntime as ort

from onboard.adapters.detector import device_name, tensorrt_version
from onboard.config import Config
from onboard.core.engines import (
    MANIFEST,
    EngineRecord,
    Input,
    Wanted,
    manifest_text,
    missing,
    parse_manifest,
)
from onboard.errors import OnboardError
from onboard.pipeline import Experts

TENSORRT = "TensorrtExecutionProvider"


def no_tensorrt_here(config: Config) -> Optional[str]:
    """Why no expert can run on TensorRT here (one line), or None when one can."""
    if TENSORRT not in config.detector.providers:
        return f"[detector] providers does not list {TENSORRT}"
    available = ort.get_available_providers()
    if TENSORRT not in available:
        return (
            f"no TensorRT here: onnxruntime {ort.__version__} has {', '.join(available)} "
            "(on a Jetson, NVIDIA's onnxruntime-gpu for JetPack brings TensorRT: "
            "deploy/README.md)"
        )
    return None


def manifest_path(config: Config) -> Path:
    return Path(config.detector.engine_cache_dir) / MANIFEST


def read_manifest(config: Config) -> Tuple[List[EngineRecord], Optional[str]]:
    """The cache's records, and why the manifest could not be read (None: it was, or
    there is none yet)."""
    path = manifest_path(config)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        return [], None
    except (OSError, UnicodeDecodeError) as error:
        return [], f"{path}: {error}"
    records, problem = parse_manifest(text)
    return records, None if problem is None else f"{path}: {problem}"


def wanted(experts: Experts, config: Config) -> List[Wanted]:
    """What each expert's engine must be built from and with, now."""
    profiles = experts.profiles()
    return [
        Wanted(
            expert=name,
            model_sha256=detector.model.model_sha256(),
            profile=profiles[name],
            fp16=config.detector.tensorrt_fp16,
            tensorrt=tensorrt_version(),
            device=device_name(),
        )
        for name, detector in experts.detectors.items()
    ]


def missing_engines(experts: Experts, config: Config) -> Dict[str, str]:
    """The experts on TensorRT whose engine is not cached as wanted, and why."""
    records, _ = read_manifest(config)
    on_tensorrt = [
        w for w in wanted(experts, config) if experts.detectors[w.expert].model.tensorrt_active
    ]
    return missing(records, on_tensorrt)


def warm_up_and_record(
    experts: Experts,
    config: Config,
    progress: Optional[Callable[[int, int], None]] = None,
    line: Optional[Callable[[int, int, str, Input, float], None]] = None,
) -> Tuple[Dict[str, int], List[EngineRecord]]:
    """Every input of both experts once (with TensorRT, each expert's engine built with
    its profile), ``line(done, total, expert, input, seconds)`` after each; with
    TensorRT, the manifest rewritten with what was built. Returns the warm-up's runs and
    the records written (none without TensorRT)."""
    times: Dict[str, List[Tuple[Input, float]]] = {}
    last: List[Tuple[str, Input, float]] = []

    def timed(expert: str, shape: Input, seconds: float) -> None:
        times.setdefault(expert, []).append((shape, seconds))
        last[:] = [(expert, shape, seconds)]

    def each(done: int, total: int) -> None:
        if line is not None and last:
            line(done, total, *last[0])
        if progress is not None:
            progress(done, total)

    runs = experts.warm_up(each, timed)
    on_tensorrt = {n for n, d in experts.detectors.items() if d.model.tensorrt_active}
    if not on_tensorrt:
        return runs, []
    now = datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ")
    built = [
        EngineRecord(
            expert=w.expert,
            model_path=experts.detectors[w.expert].path,
            model_sha256=w.model_sha256,
            profile=w.profile,
            fp16=w.fp16,
            tensorrt=w.tensorrt,
            device=w.device,
            build_s=times[w.expert][0][1] if times.get(w.expert) else 0.0,
            inputs=tuple(times.get(w.expert, [])),
            built_utc=now,
        )
        for w in wanted(experts, config)
        if w.expert in on_tensorrt
    ]
    kept = [r for r in read_manifest(config)[0] if r.expert not in on_tensorrt]
    write_manifest(config, [*kept, *built])
    return runs, built


def write_manifest(config: Config, records: Sequence[EngineRecord]) -> None:
    """The manifest, written whole (a temporary file renamed over it)."""
    path = manifest_path(config)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        partial = path.with_suffix(".json.partial")
        partial.write_text(manifest_text(records), encoding="utf-8")
        os.replace(partial, path)
    except OSError as error:
        raise OnboardError(f"onboard engines: cannot write {path}: {error}") from None
