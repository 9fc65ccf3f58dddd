"""The ONNX Runtime session of one model: providers with fallback, TensorRT's profile, the
input tensors' memory, warm-up, and runs.

Owns one onnxruntime session and no mathematics: it says what the model is as
the runtime sees it — its image input, its outputs, its ``metadata_props``
(:class:`~onboard.core.decode.ModelSignature`) — and runs inputs into raw
outputs. What the outputs mean (layouts, class names, thresholds, tiles, NMS)
is :mod:`onboard.core.decode`; the two together, a detector a frame goes
through, is :class:`onboard.pipeline.Detector`.

The providers come from the configuration in order; one this onnxruntime
build lacks is skipped with its reason kept in ``provider_notes`` (the pip
wheel has only the CPU provider; a Jetson's has TensorRT and CUDA). A model
file's labels file (class names, one a line) is read here too
(:func:`read_labels`).
"""

from __future__ import annotations

import hashlib
import logging
from pathlib import Path
from typing import Any, Callable, Dict, List, Optional, Sequence, Tuple, Union

import numpy as np
import onnxruntime as ort
from numpy.typing import NDArray

from onboard.core.classes import parse_labels
from onboard.core.decode import ModelSignature
from onboard.core.engines import Input
from onboard.errors import DetectorError
from onboard.files import FileRefused, check_file, read_text_bounded
from onboard.sections import DetectorConfig

LOG = logging.getLogger("onboard.detector")

_SHARED_ARENA: List[bool] = []


def _register_shared_arena() -> None:
    """Once a process: one CPU arena in onnxruntime's environment, which every session
    with ``session.use_env_allocators`` uses (extended by doubling, onnxruntime's
    default strategy; kSameAsRequested held 1.8 GB after the warm-up: bench arena)."""
    if _SHARED_ARENA:
        return
    info = ort.OrtMemoryInfo(
        "Cpu", ort.OrtAllocatorType.ORT_ARENA_ALLOCATOR, 0, ort.OrtMemType.DEFAULT
    )
    # OrtArenaCfg(max_mem 0: no limit, strategy 0: kNextPowerOfTwo, -1 -1: defaults).
    ort.create_and_register_allocator(info, ort.OrtArenaCfg(0, 0, -1, -1))
    _SHARED_ARENA.append(True)


def tensorrt_version() -> str:
    """The TensorRT this machine has (its Python package, as JetPack installs it), or
    "unknown"."""
    try:
        # Lazy: TensorRT is JetPack's, not a dependency; most machines have none.
        import tensorrt  # type: ignore[import-not-found]
    except ImportError:
        return "unknown"
    return str(getattr(tensorrt, "__version__", "unknown"))


def device_name() -> str:
    """The machine the engines are for: a Jetson's device-tree model, or "unknown"."""
    try:
        return Path("/proc/device-tree/model").read_text(errors="replace").strip("\0 \n")
    except OSError:
        return "unknown"


def read_labels(path: str) -> Optional[Tuple[str, ...]]:
    """The names of a labels file (one a line), None for no file; a file that cannot be read
    is a one-line error."""
    if not path:
        return None
    try:
        text = read_text_bounded(path, "labels", "labels file")
    except FileRefused as error:
        raise DetectorError(str(error)) from None
    return parse_labels(text)


def _provider_options(name: str, config: DetectorConfig) -> Dict[str, Any]:
    if name == "TensorrtExecutionProvider":
        return {
            "trt_fp16_enable": config.tensorrt_fp16,
            "trt_engine_cache_enable": True,
            "trt_engine_cache_path": config.engine_cache_dir,
        }
    return {}


class OnnxModel:
    """One model in one onnxruntime session."""

    def __init__(self, path: Union[str, Path], config: DetectorConfig) -> None:
        """A file that is not there, or that onnxruntime cannot load, is a DetectorError."""
        self.config = config
        self.path = str(path)
        if not Path(path).exists():
            raise DetectorError(f"{path}: no such model file")
        try:  # a FIFO or a device is never handed to onnxruntime
            check_file(self.path, "model", "model")
        except FileRefused as error:
            raise DetectorError(str(error)) from None
        self.provider_notes: List[str] = []
        self.profile: Dict[str, str] = {}
        self.session = self._open_session()
        for note in self.provider_notes:
            LOG.info("%s: %s", self.path, note)
        self.providers = tuple(self.session.get_providers())
        model_input = self.session.get_inputs()[0]
        outputs = self.session.get_outputs()
        #: What the model is, as the runtime sees it.
        self.signature = ModelSignature(
            input_name=model_input.name,
            input_shape=tuple(model_input.shape),
            output_names=tuple(o.name for o in outputs),
            output_shapes=tuple(tuple(o.shape) for o in outputs),
            metadata=dict(self.session.get_modelmeta().custom_metadata_map),
        )
        #: The input tensors' memory, reused frame after frame (grown to the largest
        #: input, which the warm-up reaches before the flight): a frame allocates none.
        self._input_buffer = np.empty(0, dtype=np.float32)

    def _open_session(self) -> Any:
        """An onnxruntime session of the configured providers (those this build has), with
        TensorRT's explicit profile once :meth:`use_profile` has set one."""
        config = self.config
        available = set(ort.get_available_providers())
        providers: List[Any] = []
        notes = []
        for name in config.providers:
            if name in available:
                chosen = _provider_options(name, config)
                if name == "TensorrtExecutionProvider":
                    chosen.update(self.profile)
                providers.append((name, chosen))
            else:
                notes.append(f"{name} is not in this onnxruntime build")
        self.provider_notes = notes
        if not any(p[0] == "CPUExecutionProvider" for p in providers):
            providers.append(("CPUExecutionProvider", {}))
        options = ort.SessionOptions()
        options.intra_op_num_threads = config.intra_op_threads
        options.inter_op_num_threads = config.inter_op_threads
        spin = "1" if config.spin_wait else "0"
        options.add_session_config_entry("session.intra_op.allow_spinning", spin)
        options.add_session_config_entry("session.inter_op.allow_spinning", spin)
        options.enable_mem_pattern = config.memory_pattern
        if config.shared_arena:
            _register_shared_arena()
            options.add_session_config_entry("session.use_env_allocators", "1")
        try:
            return ort.InferenceSession(self.path, options, providers=providers)
        except Exception as error:  # onnxruntime raises its own exception types
            raise DetectorError(f"{self.path}: onnxruntime cannot load it: {error}") from None

    @property
    def tensorrt_active(self) -> bool:
        """Whether TensorRT runs this model (onnxruntime-gpu with its TensorRT provider)."""
        return "TensorrtExecutionProvider" in self.providers

    def use_profile(self, profile: Dict[str, str]) -> None:
        """With TensorRT: reopen the session with this explicit optimisation profile
        (:class:`onboard.core.engines.Profile`), so that no input of the flight leaves it
        and no engine is rebuilt in flight. Without TensorRT: nothing to do."""
        if not self.tensorrt_active or profile == self.profile:
            return
        self.profile = dict(profile)
        self.session = self._open_session()
        self.providers = tuple(self.session.get_providers())

    def model_sha256(self) -> str:
        """The SHA-256 of the model file (what a cached engine was built from)."""
        digest = hashlib.sha256()
        with open(self.path, "rb") as model:
            for block in iter(lambda: model.read(1 << 20), b""):
                digest.update(block)
        return digest.hexdigest()

    def input_buffer(self, size: int) -> NDArray[np.float32]:
        """This model's flat float32 input memory, at least ``size`` values, valid until the
        next call: one thread runs a model's inputs (the service's detector thread), one at
        a time."""
        if len(self._input_buffer) < size:
            self._input_buffer = np.empty(size, dtype=np.float32)
        return self._input_buffer

    def run(self, tensor: NDArray[np.float32]) -> List[NDArray[np.float32]]:
        """The model's raw outputs (one per level for ``onboard``, one for the others), for
        a batch of inputs: in one run where the model's batch dimension is dynamic, else one
        run per input, the outputs stacked."""
        name = self.signature.input_name
        if len(tensor) == 1 or self.signature.dynamic_batch:
            outputs = self.session.run(None, {name: tensor})
            return [np.asarray(o) for o in outputs]
        runs = [self.session.run(None, {name: t[None]}) for t in tensor]
        return [np.concatenate([np.asarray(r[k]) for r in runs]) for k in range(len(runs[0]))]

    def warm_up(
        self,
        inputs: Sequence[Input],
        top: float,
        on_input: Optional[Callable[[], None]] = None,
    ) -> None:
        """Run every (batch, width, height) input once, so that no engine is built in flight;
        ``on_input`` after each.

        The inputs are noise in the model's input range, 0 to ``top``, not zeros: a blank
        input gives the decoder no candidates, so the first real frames grew the memory by
        what decoding them needs (+40 MB after READY=1 with zeros, bench arena). They are
        written into the input memory the frames reuse, grown here to the largest input.
        """
        noise = np.random.default_rng(0)
        ceiling = np.float32(top)
        largest = max((b * 3 * w * h for b, w, h in inputs), default=0)
        buffer = self.input_buffer(largest)
        for batch, width, height in inputs:
            tensor = buffer[: batch * 3 * height * width].reshape(batch, 3, height, width)
            noise.random(dtype=np.float32, out=tensor)
            tensor *= ceiling
            self.run(tensor)
            if on_input is not None:
                on_input()
