"""TensorRT engines before take-off: one optimisation profile per expert, and the record of
what was built for which model, TensorRT and device.

Pure. onnxruntime's TensorRT provider, left to itself, sets an engine's
profile from the shapes it has seen and rebuilds the engine whenever a new
shape leaves that range (minutes on a Jetson, in flight). The adaptive expert's
shapes are known before take-off (the plan's buckets, the GSD tiles' batch), so
each expert gets one explicit profile spanning all of them
(``trt_profile_min_shapes``/``opt``/``max``): one engine, built once, that no
shape of the flight leaves. The optimum is the largest input (the slowest run
sets the frame budget). The manifest (``onboard-engines.json`` in the cache)
records, per expert, the model's SHA-256, the profile, FP16, the TensorRT
version and the device it was built with, and how long each input took; an
engine is stale when any of them differs from now.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from typing import Any, Dict, List, Optional, Sequence, Tuple

MANIFEST = "onboard-engines.json"
MANIFEST_SCHEMA = "onboard.engines/1"

#: (batch, width, height) of one input the expert runs.
Input = Tuple[int, int, int]


@dataclass(frozen=True)
class Profile:
    """One TensorRT optimisation profile of a model's image input (NCHW)."""

    input_name: str
    min_nchw: Tuple[int, int, int, int]
    opt_nchw: Tuple[int, int, int, int]
    max_nchw: Tuple[int, int, int, int]

    def provider_options(self) -> Dict[str, str]:
        """onnxruntime's TensorRT provider options for this profile."""

        def dims(shape: Tuple[int, int, int, int]) -> str:
            return f"{self.input_name}:{'x'.join(str(d) for d in shape)}"

        return {
            "trt_profile_min_shapes": dims(self.min_nchw),
            "trt_profile_opt_shapes": dims(self.opt_nchw),
            "trt_profile_max_shapes": dims(self.max_nchw),
        }


def profile_for(input_name: str, inputs: Sequence[Input], channels: int = 3) -> Profile:
    """The profile that spans every input (each dimension's least and greatest); the
    optimum is the input with the most pixels (batch included)."""
    if not inputs:
        raise ValueError("a profile needs at least one input")
    batches = [b for b, _, _ in inputs]
    widths = [w for _, w, _ in inputs]
    heights = [h for _, _, h in inputs]
    largest = max(inputs, key=lambda i: (i[0] * i[1] * i[2], i))
    return Profile(
        input_name,
        (min(batches), channels, min(heights), min(widths)),
        (largest[0], channels, largest[2], largest[1]),
        (max(batches), channels, max(heights), max(widths)),
    )


@dataclass(frozen=True)
class EngineRecord:
    """What one expert's engine was built from and with, and what it cost."""

    expert: str
    model_path: str
    model_sha256: str
    profile: Dict[str, str]
    fp16: bool
    tensorrt: str
    device: str
    #: Seconds of the session's creation and first run (the build), and of each input.
    build_s: float
    inputs: Tuple[Tuple[Input, float], ...]
    built_utc: str


def manifest_text(records: Sequence[EngineRecord]) -> str:
    """The manifest's JSON."""
    entries = []
    for record in records:
        entry = asdict(record)
        entry["inputs"] = [{"input": list(i), "s": round(s, 3)} for i, s in record.inputs]
        entries.append(entry)
    return json.dumps({"schema": MANIFEST_SCHEMA, "engines": entries}, indent=2) + "\n"


def parse_manifest(text: str) -> Tuple[List[EngineRecord], Optional[str]]:
    """The records of a manifest, or why it cannot be read (then no records)."""
    try:
        data = json.loads(text)
    except ValueError as error:
        return [], f"not JSON: {error}"
    if not isinstance(data, dict) or data.get("schema") != MANIFEST_SCHEMA:
        return [], f"not an {MANIFEST_SCHEMA} manifest"
    records = []
    try:
        for entry in data["engines"]:
            inputs = tuple(
                ((int(i["input"][0]), int(i["input"][1]), int(i["input"][2])), float(i["s"]))
                for i in entry["inputs"]
            )
            records.append(
                EngineRecord(
                    expert=str(entry["expert"]),
                    model_path=str(entry["model_path"]),
                    model_sha256=str(entry["model_sha256"]),
                    profile={str(k): str(v) for k, v in dict(entry["profile"]).items()},
                    fp16=bool(entry["fp16"]),
                    tensorrt=str(entry["tensorrt"]),
                    device=str(entry["device"]),
                    build_s=float(entry["build_s"]),
                    inputs=inputs,
                    built_utc=str(entry["built_utc"]),
                )
            )
    except (KeyError, TypeError, ValueError, IndexError) as error:
        return [], f"an entry lacks or mistypes {error}"
    return records, None


@dataclass(frozen=True)
class Wanted:
    """What an expert's engine must be built from and with, now."""

    expert: str
    model_sha256: str
    profile: Dict[str, str]
    fp16: bool
    tensorrt: str
    device: str


def why_stale(record: Optional[EngineRecord], wanted: Wanted) -> Optional[str]:
    """Why the cached engine does not serve ``wanted`` (None: it does)."""
    if record is None:
        return "not built"
    if record.model_sha256 != wanted.model_sha256:
        return "the model changed since it was built"
    if record.profile != wanted.profile:
        return "the flight envelope's input shapes changed (camera, buckets, tiles)"
    if record.fp16 != wanted.fp16:
        return f"built with tensorrt_fp16 = {str(record.fp16).lower()}"
    if record.tensorrt != wanted.tensorrt:
        return f"built with TensorRT {record.tensorrt}, this is {wanted.tensorrt}"
    if record.device != wanted.device:
        return f"built on {record.device}, this is {wanted.device}"
    return None


def missing(records: Sequence[EngineRecord], wanted: Sequence[Wanted]) -> Dict[str, str]:
    """Each expert whose engine is not cached as wanted, and why."""
    latest: Dict[str, EngineRecord] = {r.expert: r for r in records}
    reasons = {w.expert: why_stale(latest.get(w.expert), w) for w in wanted}
    return {expert: why for expert, why in reasons.items() if why is not None}


def record_line(record: EngineRecord, stale: Optional[str]) -> str:
    """One line of ``onboard engines list``."""
    state = "cached" if stale is None else f"stale: {stale}"
    shapes = (
        record.profile.get("trt_profile_min_shapes", "fixed"),
        record.profile.get("trt_profile_max_shapes", "fixed"),
    )
    return (
        f"{record.expert}: {state}; {record.model_path} (sha256 {record.model_sha256[:12]}), "
        f"profile {shapes[0]} .. {shapes[1]}, {'FP16' if record.fp16 else 'FP32'}, "
        f"TensorRT {record.tensorrt} on {record.device}, built in {record.build_s:.1f} s "
        f"at {record.built_utc}"
    )


def build_line(done: int, total: int, expert: str, shape: Input, seconds: float) -> str:
    """One progress line of ``onboard engines build``: a bar, the input, its time."""
    width = 20
    filled = round(width * done / total) if total else width
    bar = "#" * filled + "." * (width - filled)
    batch, w, h = shape
    return f"[{bar}] {done}/{total} {expert} {batch}x3x{h}x{w}: {seconds:.1f} s"


def manifest_dict(records: Sequence[EngineRecord]) -> Dict[str, Any]:
    """The manifest as a dictionary (for ``--json``)."""
    parsed: Dict[str, Any] = json.loads(manifest_text(records))
    return parsed
