"""The ONNX Runtime detector: one session per model, providers with fallback, warm-up.

Owns one onnxruntime session. What the model is comes from the model itself
(its ``metadata_props``), not from a second copy in the configuration:

- ``onboard.layout`` (or ``--layout`` for a model of your own): onboard
  (our detectors, with ``onboard.strides``), yolov8, yolov5, yolox or
  efficientdet — how to decode the output (:mod:`onboard.core.boxes`);
- ``onboard.classes`` — a JSON list of class names (Ultralytics exports carry
  ``names`` instead, a Python dict literal; both are read);
- ``onboard.input`` — JSON ``{"channels": "rgb"|"bgr", "scale": 1/255, "pad_value": 114}``,
  optionally with per-channel ``"mean"`` and ``"std"`` applied after the scale;
  without it the layout's own pre-processing applies (YOLOX: BGR 0–255, pad
  114; Ultralytics: RGB /255, pad 114; ours: RGB /255, pad 0);
- ``onboard.reference`` — JSON ``{"class", "length_m", "width_m",
  "area_px2", "gsd_m_per_px"}``: the object size an adaptive model was
  trained for. It replaces the configuration's reference, so that a model
  always runs at the GSD it learnt (:meth:`OnnxDetector.policy`).

A model whose input height and width are symbolic takes the adaptive plan's
input size; one with a fixed input is letterboxed into it. The providers come
from the configuration in order; one this onnxruntime build lacks is skipped
with its reason kept in ``provider_notes`` (the pip wheel has only the CPU
provider; a Jetson's has TensorRT and CUDA).
"""

from __future__ import annotations

import ast
import json
import logging
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Callable, Dict, List, Optional, Sequence, Tuple, Union

import numpy as np
from numpy.typing import NDArray

from onboard.core.boxes import (
    LAYOUTS,
    Detections,
    batched_nms,
    concatenate,
    decode_detr,
    decode_efficientdet,
    decode_nms,
    decode_onboard,
    decode_yolov5,
    decode_yolov8,
    decode_yolox,
    guess_layout,
    layout_class_count,
    score_filter,
)
from onboard.core.classes import default_map, map_classes, parse_labels, resolve_class_names
from onboard.core.resize import (
    boxes_input_to_native,
    cut_by_tile_edge,
    policy_for_stride,
    tile_boxes_to_native,
)
from onboard.errors import OnboardError
from onboard.preprocess import prepare_input
from onboard.sections import AdaptiveConfig, DetectorConfig
from onboard.types import ResizePlan, SizeWH

LOG = logging.getLogger("onboard.detector")

#: Each layout's own pre-processing, used when the model does not say.
LAYOUT_INPUT = {
    "onboard": {"channels": "rgb", "scale": 1 / 255.0, "pad_value": 0},
    "yolov8": {"channels": "rgb", "scale": 1 / 255.0, "pad_value": 114},
    "yolov5": {"channels": "rgb", "scale": 1 / 255.0, "pad_value": 114},
    "yolox": {"channels": "bgr", "scale": 1.0, "pad_value": 114},
    "yolox-decoded": {"channels": "bgr", "scale": 1.0, "pad_value": 114},
    # zylo117's EfficientDet: ImageNet normalisation after scaling to 0–1.
    # DETR-style exports (RT-DETR, D-FINE): RGB 0–1; RF-DETR's ImageNet mean/std come from
    # onboard.input. Models with NMS in the graph: as the YOLOs they usually are.
    "detr": {"channels": "rgb", "scale": 1 / 255.0, "pad_value": 0},
    "nms": {"channels": "rgb", "scale": 1 / 255.0, "pad_value": 114},
    "efficientdet": {
        "channels": "rgb",
        "scale": 1 / 255.0,
        "pad_value": 0,
        "mean": [0.485, 0.456, 0.406],
        "std": [0.229, 0.224, 0.225],
    },
}


class DetectorError(OnboardError):
    """A model that cannot be loaded or understood; the message names the file."""


@dataclass(frozen=True)
class ModelSpec:
    """What the runtime knows of a model, from its metadata."""

    path: str
    name: str
    layout: str
    classes: Tuple[str, ...]
    #: Where the names came from: metadata, a labels file, or placeholders.
    classes_from: str
    channels: str
    input_scale: float
    pad_value: float
    #: "bottom-right" (the frame at the input's top-left corner) or "centre".
    padding: str
    #: Per-channel normalisation after scaling (None: none).
    mean: Optional[Tuple[float, float, float]]
    std: Optional[Tuple[float, float, float]]
    input_name: str
    #: (width, height) for a fixed-size model; None when height and width are dynamic.
    fixed_input_wh: Optional[SizeWH]
    #: The batch dimension is symbolic: GSD tiles go through in one run.
    dynamic_batch: bool
    #: Feature-map strides of an ``onboard`` model, one per output.
    strides: Tuple[int, ...]
    #: What every input side must be a multiple of: the model's largest stride (ours from
    #: onboard.strides, Ultralytics' metadata ``stride``); 1 when the model does not say.
    stride_px: int
    #: The reference object an adaptive model was trained for (``onboard.reference``).
    reference: Optional[Dict[str, Any]]
    metadata: Dict[str, str]


def _metadata_names(metadata: Dict[str, str], path: str) -> List[Tuple[str, Optional[List[str]]]]:
    """The class names the model itself carries: ours, then Ultralytics' (each None when
    absent)."""
    ours: Optional[List[str]] = None
    if "onboard.classes" in metadata:
        listed = _json_metadata(metadata, "onboard.classes", path)
        if not (isinstance(listed, list) and all(isinstance(n, str) for n in listed)):
            raise DetectorError(f"{path}: metadata onboard.classes is not a list of names")
        ours = listed
    theirs: Optional[List[str]] = None
    if "names" in metadata:  # Ultralytics: "{0: 'person', 1: 'bicycle', ...}"
        try:
            names = ast.literal_eval(metadata["names"])
            theirs = [str(names[k]) for k in sorted(names)]
        except (ValueError, SyntaxError, TypeError, AttributeError):
            raise DetectorError(f"{path}: metadata 'names' is not a dict of class names") from None
    return [("metadata onboard.classes", ours), ("metadata names", theirs)]


#: Where a model wants the padding: metadata onboard.input "pad" → our name for it.
PADDINGS = {
    "bottom-right": "bottom-right",
    "top-left": "bottom-right",
    "centre": "centre",
    "center": "centre",
}


def _padding(value: Any, path: str) -> str:
    if value not in PADDINGS:
        raise DetectorError(
            f"{path}: onboard.input pad must be one of {', '.join(sorted(PADDINGS))}, got {value!r}"
        )
    return PADDINGS[value]


def _model_stride(metadata: Dict[str, str], strides: Tuple[int, ...], path: str) -> int:
    if strides:
        return max(strides)
    if "stride" in metadata:  # Ultralytics: "32"
        try:
            stride = int(str(metadata["stride"]).strip())
        except ValueError:
            raise DetectorError(f"{path}: metadata 'stride' is not a number") from None
        if stride <= 0:
            raise DetectorError(f"{path}: metadata 'stride' must be > 0, got {stride}")
        return stride
    return 1


def _labels_file(path: str) -> Optional[List[str]]:
    """The names of a labels file (one a line), None for no file; a file that cannot be read
    is a one-line error."""
    if not path:
        return None
    try:
        text = Path(path).read_text(encoding="utf-8")
    except FileNotFoundError:
        raise DetectorError(f"{path}: no such labels file") from None
    except (OSError, UnicodeDecodeError) as error:
        raise DetectorError(f"{path}: cannot read the labels file: {error}") from None
    return list(parse_labels(text))


def _json_metadata(metadata: Dict[str, str], key: str, path: str) -> Any:
    try:
        return json.loads(metadata[key])
    except json.JSONDecodeError as error:
        raise DetectorError(f"{path}: metadata {key!r} is not JSON: {error.msg}") from None


def _triple(value: Any, name: str, path: str) -> Optional[Tuple[float, float, float]]:
    if value is None:
        return None
    if not (isinstance(value, list) and len(value) == 3):
        raise DetectorError(f"{path}: onboard.input {name} must be three numbers, got {value!r}")
    return (float(value[0]), float(value[1]), float(value[2]))


_SHARED_ARENA: List[bool] = []


def _register_shared_arena() -> None:
    """Once a process: one CPU arena in onnxruntime's environment, which every session
    with ``session.use_env_allocators`` uses (extended by doubling, onnxruntime's
    default strategy; kSameAsRequested held 1.8 GB after the warm-up: bench arena)."""
    import onnxruntime as ort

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
        import tensorrt  # type: ignore[import-not-found]  # JetPack's, not a dependency
    except ImportError:
        return "unknown"
    return str(getattr(tensorrt, "__version__", "unknown"))


def device_name() -> str:
    """The machine the engines are for: a Jetson's device-tree model, or "unknown"."""
    try:
        return Path("/proc/device-tree/model").read_text(errors="replace").strip("\0 \n")
    except OSError:
        return "unknown"


def _provider_options(name: str, config: DetectorConfig) -> Dict[str, Any]:
    if name == "TensorrtExecutionProvider":
        return {
            "trt_fp16_enable": config.tensorrt_fp16,
            "trt_engine_cache_enable": True,
            "trt_engine_cache_path": config.engine_cache_dir,
        }
    return {}


class OnnxDetector:
    """One model in one onnxruntime session."""

    def __init__(
        self,
        path: Union[str, Path],
        config: DetectorConfig,
        layout: Optional[str] = None,
        labels_file: str = "",
    ) -> None:
        """``layout`` and ``labels_file`` (empty: ``[detector] labels_file``) override what
        the model's metadata says."""
        self.config = config
        self.path = str(path)
        if not Path(path).is_file():
            raise DetectorError(f"{path}: no such model file")
        self.provider_notes: List[str] = []
        self.profile: Dict[str, str] = {}
        self.session = self._open_session()
        for note in self.provider_notes:
            LOG.info("%s: %s", self.path, note)
        self.providers = tuple(self.session.get_providers())
        self.spec = self._spec(layout, labels_file or config.labels_file)
        class_map = dict(config.class_map) or default_map(self.spec.classes)
        mapped, problem = map_classes(self.spec.classes, class_map, config.unmapped == "keep")
        if problem is not None:
            raise DetectorError(f"{self.path}: [detector] {problem}")
        #: Each model class in the service's taxonomy; None: dropped.
        self.mapped = mapped
        self._mapped_kept = np.array([m is not None for m in mapped], dtype=bool)
        self._policies: Dict[AdaptiveConfig, AdaptiveConfig] = {}
        # Fixed for the session's life: worked out once, not per frame.
        self.thresholds = self.class_thresholds()
        self._output_names = [o.name.lower() for o in self.session.get_outputs()]
        #: The input tensors' memory, reused frame after frame (grown to the largest
        #: input, which the warm-up reaches before the flight): a frame allocates none.
        self._input_buffer = np.empty(0, dtype=np.float32)

    def _open_session(self) -> Any:
        """An onnxruntime session of the configured providers (those this build has), with
        TensorRT's explicit profile once :meth:`use_profile` has set one."""
        import onnxruntime as ort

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
        import hashlib

        digest = hashlib.sha256()
        with open(self.path, "rb") as model:
            for block in iter(lambda: model.read(1 << 20), b""):
                digest.update(block)
        return digest.hexdigest()

    def _spec(self, layout: Optional[str], labels_file: str) -> ModelSpec:
        metadata = dict(self.session.get_modelmeta().custom_metadata_map)
        shapes = [list(o.shape) for o in self.session.get_outputs()]
        chosen = layout or metadata.get("onboard.layout")
        candidates = _metadata_names(metadata, self.path)
        if chosen is None:
            outputs = [o.name for o in self.session.get_outputs()]
            carried = next((len(n) for _, n in candidates if n), None)
            # The ultralytics package writes its task and version; YOLOv5's repository does not.
            ultralytics = "task" in metadata and "names" in metadata
            chosen = guess_layout(outputs, shapes, carried, ultralytics)
        if chosen not in LAYOUTS:
            what = "unknown" if chosen is not None else "not recognised from its outputs"
            raise DetectorError(
                f"{self.path}: output layout {chosen or shapes} {what}; give one of "
                f"{', '.join(LAYOUTS)} ([experts] bev_layout/baseline_layout, or --layout)"
            )
        count, problem = layout_class_count(chosen, shapes)
        if problem is not None:
            raise DetectorError(f"{self.path}: {problem}")
        candidates.append((f"labels file {labels_file}", _labels_file(labels_file)))
        names, problem = resolve_class_names(candidates, count)
        if names is None:
            raise DetectorError(f"{self.path}: {problem}")
        if names.warning is not None:
            LOG.warning("%s: %s", self.path, names.warning)
        preprocessing: Dict[str, Any] = dict(LAYOUT_INPUT[chosen])
        if "onboard.input" in metadata:
            preprocessing.update(_json_metadata(metadata, "onboard.input", self.path))
        strides: Tuple[int, ...] = ()
        if chosen == "onboard":
            if "onboard.strides" not in metadata:
                raise DetectorError(f"{self.path}: layout onboard needs metadata onboard.strides")
            strides = tuple(int(s) for s in _json_metadata(metadata, "onboard.strides", self.path))
            if len(strides) != len(self.session.get_outputs()):
                raise DetectorError(
                    f"{self.path}: {len(self.session.get_outputs())} outputs but "
                    f"onboard.strides has {len(strides)}"
                )
        reference = None
        if "onboard.reference" in metadata:
            reference = _json_metadata(metadata, "onboard.reference", self.path)
        model_input = self.session.get_inputs()[0]
        shape = list(model_input.shape)
        if len(shape) != 4:
            raise DetectorError(f"{self.path}: input {model_input.name!r} is not NCHW: {shape}")
        height, width = shape[2], shape[3]
        fixed = (width, height) if isinstance(width, int) and isinstance(height, int) else None
        dynamic_batch = not (isinstance(shape[0], int) and shape[0] > 0)
        return ModelSpec(
            path=self.path,
            name=metadata.get("onboard.name", Path(self.path).stem),
            layout=chosen,
            classes=names.names,
            classes_from=names.source,
            channels=str(preprocessing["channels"]),
            input_scale=float(preprocessing["scale"]),
            pad_value=float(preprocessing["pad_value"]),
            mean=_triple(preprocessing.get("mean"), "mean", self.path),
            std=_triple(preprocessing.get("std"), "std", self.path),
            padding=_padding(preprocessing.get("pad", "bottom-right"), self.path),
            input_name=model_input.name,
            fixed_input_wh=fixed,
            dynamic_batch=dynamic_batch,
            strides=strides,
            stride_px=_model_stride(metadata, strides, self.path),
            reference=reference,
            metadata=metadata,
        )

    def policy(self, configured: AdaptiveConfig) -> AdaptiveConfig:
        """The resize policy for this model: the configured one, with the model's reference.

        A model trained for cars of 450 px² must see cars of 450 px², whatever
        the configuration says; bounds and buckets stay the configuration's
        (they are the deployment's: memory, engines), rounded up to the model's stride
        where it is coarser than the configured one (Ultralytics: 32).
        """
        # Asked for every frame, the same configured policy every time: worked out once.
        found = self._policies.get(configured)
        if found is None:
            found = self._policies[configured] = self._policy(configured)
        return found

    def _policy(self, configured: AdaptiveConfig) -> AdaptiveConfig:
        configured = policy_for_stride(configured, self.spec.stride_px)
        reference = self.spec.reference
        if not reference:
            return configured
        return replace(
            configured,
            reference_class=str(reference.get("class", configured.reference_class)),
            reference_length_m=float(reference.get("length_m", configured.reference_length_m)),
            reference_width_m=float(reference.get("width_m", configured.reference_width_m)),
            reference_area_px2=float(reference.get("area_px2", configured.reference_area_px2)),
        )

    # -- one frame ---------------------------------------------------------------------

    def prepare(self, image_bgr: NDArray[np.uint8], plan: ResizePlan) -> NDArray[np.float32]:
        """Resize, pad and normalise a frame into the model's NCHW float input.

        The tensor is this detector's input buffer, valid until the next ``prepare``: one
        thread runs a detector's frames (the service's detector thread), one at a time.
        """
        spec = self.spec
        width, height = plan.input_wh
        size = max(1, len(plan.tiles)) * 3 * width * height
        if len(self._input_buffer) < size:
            self._input_buffer = np.empty(size, dtype=np.float32)
        return prepare_input(
            image_bgr,
            plan,
            spec.channels,
            spec.input_scale,
            spec.pad_value,
            spec.mean,
            spec.std,
            self._input_buffer,
        )

    def infer(self, tensor: NDArray[np.float32]) -> List[NDArray[np.float32]]:
        """The model's raw outputs (one per level for ``onboard``, one for the others), for
        a batch of inputs: in one run where the model's batch dimension is dynamic, else one
        run per input, the outputs stacked."""
        if len(tensor) == 1 or self.spec.dynamic_batch:
            outputs = self.session.run(None, {self.spec.input_name: tensor})
            return [np.asarray(o) for o in outputs]
        runs = [self.session.run(None, {self.spec.input_name: t[None]}) for t in tensor]
        return [np.concatenate([np.asarray(r[k]) for r in runs]) for k in range(len(runs[0]))]

    def decode(self, outputs: Sequence[NDArray[np.float32]], plan: ResizePlan) -> Detections:
        """Raw outputs → thresholded, per-class NMS'd detections in native pixels, the classes
        the map drops left out; outputs that do not fit the layout are a DetectorError.

        With GSD tiles, each tile's boxes are taken back to the frame, those cut by a tile
        edge inside the frame dropped (a neighbour holds the whole object), then NMS runs
        over the whole frame."""
        found = []
        for index, origin in enumerate(plan.tiles or ((0, 0),)):
            item = self._decode_item([o[index : index + 1] for o in outputs], plan)
            if plan.tiles:
                whole = np.flatnonzero(~cut_by_tile_edge(item.boxes_xyxy, plan, origin))
                item = item.take(whole)
                boxes = tile_boxes_to_native(item.boxes_xyxy, plan, origin)
            else:
                boxes = boxes_input_to_native(item.boxes_xyxy, plan)
            found.append(Detections(boxes, item.scores, item.classes))
        kept = batched_nms(concatenate(found), self.config.iou_threshold)
        # A box wholly in the padding maps to nothing in the frame.
        area = (kept.boxes_xyxy[:, 2] - kept.boxes_xyxy[:, 0]) * (
            kept.boxes_xyxy[:, 3] - kept.boxes_xyxy[:, 1]
        )
        return kept.take(np.flatnonzero(area > 0))

    def _decode_item(self, outputs: Sequence[NDArray[np.float32]], plan: ResizePlan) -> Detections:
        """One input's outputs → detections above their thresholds, of mapped classes, in
        model-input pixels."""
        try:
            found = self._decode_layout(outputs, plan)
        except (ValueError, IndexError) as error:
            shapes = [list(o.shape) for o in outputs]
            raise DetectorError(
                f"{self.path}: outputs {shapes} do not fit layout {self.spec.layout}: {error}"
            ) from None
        if len(found) and int(found.classes.max()) >= len(self.spec.classes):
            raise DetectorError(
                f"{self.path}: the model's output has more classes than the "
                f"{len(self.spec.classes)} names of its {self.spec.classes_from}"
            )
        found = score_filter(found, self.config.score_threshold, self.thresholds)
        return found.take(np.flatnonzero(self._mapped_kept[found.classes]))

    def _decode_layout(
        self, outputs: Sequence[NDArray[np.float32]], plan: ResizePlan
    ) -> Detections:
        layout = self.spec.layout
        thresholds = self.thresholds
        if layout == "onboard":
            found = decode_onboard(outputs, self.spec.strides, min(thresholds))
        elif layout == "yolov8":
            found = decode_yolov8(outputs[0])
        elif layout in ("yolov5", "yolox-decoded"):
            # YOLOX exported with its decoding in the graph is YOLOv5's layout.
            found = decode_yolov5(outputs[0])
        elif layout == "yolox":
            found = decode_yolox(outputs[0], (plan.input_wh[1], plan.input_wh[0]))
        elif layout == "detr":
            boxes, logits = self._pair_outputs(outputs)
            found = decode_detr(boxes, logits, (plan.input_wh[1], plan.input_wh[0]))
        elif layout == "nms":
            found = decode_nms(*self._nms_outputs(outputs))
        else:
            regression, classification = self._pair_outputs(outputs)
            found = decode_efficientdet(
                regression, classification, (plan.input_wh[1], plan.input_wh[0])
            )
        return found

    def _nms_outputs(
        self, outputs: Sequence[NDArray[np.float32]]
    ) -> Tuple[NDArray[Any], NDArray[Any], NDArray[Any], Optional[NDArray[Any]]]:
        """(boxes, scores, classes, count) of a model with NMS in its graph: by output name
        (box, score, class/label, num), else by shape and type."""
        named: Dict[str, NDArray[Any]] = {}
        for name, output in zip(self._output_names, outputs):
            for role, words in (
                ("num", ("num",)),
                ("boxes", ("box",)),
                ("scores", ("score",)),
                ("classes", ("class", "label")),
            ):
                if role not in named and any(w in name for w in words):
                    named[role] = output
                    break
        if not {"boxes", "scores", "classes"} <= set(named):
            boxes = [o for o in outputs if o.ndim == 3 and o.shape[-1] == 4]
            flat = [o for o in outputs if o.ndim == 2 and o.size > 1]
            counts = [o for o in outputs if o.size == 1]
            if not boxes or len(flat) < 2:
                raise ValueError("no boxes [1, K, 4], scores [1, K] and classes [1, K]")
            floats = [o for o in flat if np.issubdtype(o.dtype, np.floating)]
            ints = [o for o in flat if not np.issubdtype(o.dtype, np.floating)]
            scores, classes = (floats[0], ints[0]) if floats and ints else (flat[0], flat[1])
            named = {"boxes": boxes[0], "scores": scores, "classes": classes}
            if counts:
                named["num"] = counts[0]
        return named["boxes"], named["scores"], named["classes"], named.get("num")

    def _pair_outputs(
        self, outputs: Sequence[NDArray[np.float32]]
    ) -> Tuple[NDArray[np.float32], NDArray[np.float32]]:
        """(boxes, class scores) of EfficientDet or DETR: by output name, else the first
        ``[1, N, 4]`` first."""
        names = self._output_names
        by_name = {
            ("box" in n or "regress" in n): o
            for n, o in zip(names, outputs)
            if ("box" in n or "regress" in n or "class" in n or "score" in n or "logit" in n)
        }
        if len(by_name) == 2:
            return by_name[True], by_name[False]
        three_d = [o for o in outputs if o.ndim == 3]
        boxes = next((o for o in three_d if o.shape[2] == 4), None)
        if boxes is None or len(three_d) < 2:
            raise DetectorError(
                f"{self.path}: a {self.spec.layout} model returns boxes [1, N, 4] and "
                f"class scores [1, N, nc]; got {[list(o.shape) for o in outputs]}"
            )
        others = [o for o in three_d if o is not boxes]
        return boxes, others[0]

    def detect(self, image_bgr: NDArray[np.uint8], plan: ResizePlan) -> Detections:
        return self.decode(self.infer(self.prepare(image_bgr, plan)), plan)

    def warm_up_inputs(
        self, shapes: Sequence[SizeWH], max_batch: int = 1
    ) -> List[Tuple[int, int, int]]:
        """(batch, width, height) of every input :meth:`warm_up` runs. A fixed-size model
        has one shape, its own (and, for GSD tiles in one batch, its largest batch)."""
        fixed = self.spec.fixed_input_wh
        wanted = [fixed] if fixed else list(shapes)
        inputs = [(1, w, h) for w, h in (s for s in wanted if s is not None)]
        if fixed and self.spec.dynamic_batch and max_batch > 1:
            # GSD tiles go as one batch: its largest size too (the engine's profile range).
            inputs.append((max_batch, fixed[0], fixed[1]))
        return inputs

    def warm_up(
        self,
        shapes: Sequence[SizeWH],
        max_batch: int = 1,
        on_input: Optional[Callable[[], None]] = None,
    ) -> List[SizeWH]:
        """Run every input shape once, so that no engine is built in flight; ``on_input``
        after each.

        Returns the shapes run. A fixed-size model has one shape, its own.
        """
        inputs = self.warm_up_inputs(shapes, max_batch)
        # Noise in the model's input range, not zeros: a blank input gives the decoder no
        # candidates, so the first real frames grew the memory by what decoding them
        # needs (+40 MB after READY=1 with zeros, bench arena); noise reaches it here.
        noise = np.random.default_rng(0)
        top = np.float32(255.0 * self.spec.input_scale)
        # In the input buffer that the frames reuse, grown here to the largest input.
        largest = max((b * 3 * w * h for b, w, h in inputs), default=0)
        if len(self._input_buffer) < largest:
            self._input_buffer = np.empty(largest, dtype=np.float32)
        for batch, width, height in inputs:
            tensor = self._input_buffer[: batch * 3 * height * width].reshape(
                batch, 3, height, width
            )
            noise.random(dtype=np.float32, out=tensor)
            tensor *= top
            self.infer(tensor)
            if on_input is not None:
                on_input()
        return [(w, h) for b, w, h in inputs if b == 1]

    def class_thresholds(self) -> List[float]:
        """Each class's score threshold: the configured one of its name, else of its mapped
        name, else the common one."""
        by_class = dict(self.config.class_score_thresholds)
        common = self.config.score_threshold
        return [
            by_class.get(name, by_class.get(mapped or "", common))
            for name, mapped in zip(self.spec.classes, self.mapped)
        ]

    def class_name(self, index: int) -> str:
        """The model's own name of a class."""
        classes = self.spec.classes
        return classes[index] if 0 <= index < len(classes) else str(index)

    @property
    def service_classes(self) -> Tuple[str, ...]:
        """Every class's name in the service's taxonomy, by class index."""
        return tuple(self.mapped_name(i) for i in range(len(self.spec.classes)))

    def mapped_name(self, index: int) -> str:
        """A class's name in the service's taxonomy (the class map's)."""
        mapped = self.mapped[index] if 0 <= index < len(self.mapped) else None
        return mapped if mapped is not None else self.class_name(index)
