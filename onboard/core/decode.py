"""What a detector's outputs mean: the model's spec from what the runtime says of it, the
output layouts, and a model's outputs → detections in native pixels, by class.

Pure (numpy only), tested on arrays without onnxruntime. The runtime
(:mod:`onboard.adapters.detector`) opens the model, says what it is — its
input, its outputs' names and shapes, its metadata (:class:`ModelSignature`)
— and runs it; :func:`model_spec` reads that into a :class:`ModelSpec`, and a
:class:`Decoder` turns each run's outputs into detections: the layout decoded,
each class's score threshold, the classes the map drops left out, GSD tiles
taken back to the frame, per-class NMS (:func:`~onboard.core.boxes.batched_nms`).

What the model is comes from the model itself (its ``metadata_props``), not
from a second copy in the configuration:

- ``onboard.layout`` (or ``--layout`` for a model of your own): onboard
  (our detectors, with ``onboard.strides``), yolov8, yolov5, yolox,
  yolox-decoded, efficientdet, detr or nms — how to decode the output;
- ``onboard.classes`` — a JSON list of class names (Ultralytics exports carry
  ``names`` instead, a Python dict literal; both are read);
- ``onboard.input`` — JSON ``{"channels": "rgb"|"bgr", "scale": 1/255, "pad_value": 114}``,
  optionally with per-channel ``"mean"`` and ``"std"`` applied after the scale;
  without it the layout's own pre-processing applies (YOLOX: BGR 0–255, pad
  114; Ultralytics: RGB /255, pad 114; ours: RGB /255, pad 0);
- ``onboard.reference`` — JSON ``{"class", "length_m", "width_m",
  "area_px2", "gsd_m_per_px"}``: the object size an adaptive model was
  trained for. It replaces the configuration's reference, so that a model
  always runs at the GSD it learnt (:func:`model_policy`).

Layouts (bring your own model); boxes are (x1, y1, x2, y2) in model-input
pixels until the decoder takes them back to native pixels:

- ``yolov8`` — Ultralytics YOLOv8/v11 export: ``[1, 4 + nc, N]``, rows
  cx, cy, w, h then one score per class (already sigmoid), no objectness;
- ``yolov5`` — Ultralytics YOLOv5 export: ``[1, N, 5 + nc]``, cx, cy, w, h,
  objectness, class scores (sigmoid applied); score = objectness × class;
- ``yolox`` — YOLOX export without decoding (``decode_in_inference=False``):
  ``[1, N, 5 + nc]`` of raw grid offsets over strides 8, 16, 32 (row-major per
  level), cx = (x + grid_x) · stride, w = exp(w) · stride, scores as yolov5;
  ``yolox-decoded``, YOLOX with its decoding in the graph, is YOLOv5's layout;
- ``efficientdet`` — EfficientDet exports (zylo117/Yet-Another-EfficientDet
  style): ``regression [1, N, 4]`` as (dy, dx, dh, dw) against anchors and
  ``classification [1, N, nc]`` (sigmoid applied); anchors over strides 8 to
  128, scale 4, three octave scales × three aspect ratios per cell, cell by
  cell in row-major order (:func:`efficientdet_anchors`);
- ``detr`` — DETR-style end-to-end outputs (RT-DETR, RF-DETR, D-FINE);
- ``nms`` — a model with NMS in its graph (boxes, scores, classes, a count);
- ``onboard`` — our own detectors (``tools/nets.py``): one raw map per
  feature level, ``[1, 4 + nc, H/s, W/s]``: the box centre's offset from the
  cell centre in strides (2), log width and height in strides (2), then class
  logits (sigmoid here, not in the graph). One prediction per cell.
"""

from __future__ import annotations

import ast
import json
from dataclasses import dataclass, replace
from functools import lru_cache
from typing import Any, Dict, List, Optional, Sequence, Tuple, Union

import numpy as np
from numpy.typing import NDArray

from onboard.core.boxes import (
    Detections,
    FloatArray,
    batched_nms,
    concatenate,
    cxcywh_to_xyxy,
)
from onboard.core.classes import default_map, did_you_mean, map_classes, resolve_class_names
from onboard.core.engines import Input
from onboard.core.resize import (
    boxes_input_to_native,
    cut_by_tile_edge,
    policy_for_stride,
    tile_boxes_to_native,
)
from onboard.errors import DetectorError
from onboard.sections import LAYOUTS, AdaptiveConfig, DetectorConfig
from onboard.types import ResizePlan, SizeWH

#: Model outputs as they come: float32 or float64.
RawArray = NDArray[Any]
#: A dimension of a shape as the runtime reports it: a number, or a symbol.
Dim = Union[int, str, None]

#: EfficientDet's anchors (its defaults, as its exports use them).
EFFICIENTDET_STRIDES = (8, 16, 32, 64, 128)
EFFICIENTDET_ANCHOR_SCALE = 4.0
EFFICIENTDET_OCTAVES = (1.0, 2.0 ** (1.0 / 3.0), 2.0 ** (2.0 / 3.0))
EFFICIENTDET_RATIOS = ((1.0, 1.0), (1.4, 0.7), (0.7, 1.4))

#: ``onboard`` layout: log sizes are clamped here before exp, in training and decoding.
LOG_SIZE_LIMIT = 6.0


# -- what the model is -------------------------------------------------------------------

#: Each layout's own pre-processing, used when the model does not say.
LAYOUT_INPUT: Dict[str, Dict[str, Any]] = {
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

#: Where a model wants the padding: metadata onboard.input "pad" → our name for it.
PADDINGS = {
    "bottom-right": "bottom-right",
    "top-left": "bottom-right",
    "centre": "centre",
    "center": "centre",
}


@dataclass(frozen=True)
class ModelSignature:
    """What the runtime says of a model: its image input, its outputs, its metadata."""

    input_name: str
    #: NCHW, each dimension a number or a symbol.
    input_shape: Tuple[Dim, ...]
    output_names: Tuple[str, ...]
    output_shapes: Tuple[Tuple[Dim, ...], ...]
    metadata: Dict[str, str]

    @property
    def fixed_input_wh(self) -> Optional[SizeWH]:
        """(width, height) of a fixed-size input; None where either is symbolic (or the
        input is no NCHW)."""
        if len(self.input_shape) != 4:
            return None
        height, width = self.input_shape[2], self.input_shape[3]
        return (width, height) if isinstance(width, int) and isinstance(height, int) else None

    @property
    def dynamic_batch(self) -> bool:
        """The batch dimension is symbolic: several inputs go through in one run."""
        batch = self.input_shape[0] if self.input_shape else None
        return not (isinstance(batch, int) and batch > 0)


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
    #: The outputs' names, in the runtime's order (how DETR, EfficientDet and NMS outputs
    #: are told apart).
    output_names: Tuple[str, ...] = ()
    #: What the one who runs it should be told of its class names (placeholders), or None.
    classes_warning: Optional[str] = None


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


def model_spec(
    signature: ModelSignature,
    path: str,
    default_name: str,
    layout: Optional[str] = None,
    labels: Optional[Sequence[str]] = None,
    labels_file: str = "",
) -> ModelSpec:
    """What a model is, from what the runtime says of it (``path`` names it in the
    errors; ``default_name``, its file's stem, names it where its metadata does not):
    ``layout`` (else its metadata's, else what its outputs show), its class
    names (its metadata's, else ``labels`` — the lines of ``labels_file`` —, else
    placeholders, checked against its outputs' class count), its pre-processing, its
    strides and reference. A model that cannot be understood is a one-line
    :class:`~onboard.errors.DetectorError` naming ``path``."""
    metadata = dict(signature.metadata)
    shapes = [list(s) for s in signature.output_shapes]
    chosen = layout or metadata.get("onboard.layout")
    candidates = _metadata_names(metadata, path)
    if chosen is None:
        carried = next((len(n) for _, n in candidates if n), None)
        # The ultralytics package writes its task and version; YOLOv5's repository does not.
        ultralytics = "task" in metadata and "names" in metadata
        chosen = guess_layout(signature.output_names, shapes, carried, ultralytics)
    if chosen not in LAYOUTS:
        what = "unknown" if chosen is not None else "not recognised from its outputs"
        raise DetectorError(
            f"{path}: output layout {chosen or shapes} {what}; give one of "
            f"{', '.join(LAYOUTS)} ([experts] bev_layout/baseline_layout, or --layout)"
        )
    count, problem = layout_class_count(chosen, shapes)
    if problem is not None:
        raise DetectorError(f"{path}: {problem}")
    candidates.append((f"labels file {labels_file}", None if labels is None else list(labels)))
    names, problem = resolve_class_names(candidates, count)
    if names is None:
        raise DetectorError(f"{path}: {problem}")
    preprocessing: Dict[str, Any] = dict(LAYOUT_INPUT[chosen])
    if "onboard.input" in metadata:
        preprocessing.update(_json_metadata(metadata, "onboard.input", path))
    outputs = len(signature.output_shapes)
    strides: Tuple[int, ...] = ()
    if chosen == "onboard":
        if "onboard.strides" not in metadata:
            raise DetectorError(f"{path}: layout onboard needs metadata onboard.strides")
        strides = tuple(int(s) for s in _json_metadata(metadata, "onboard.strides", path))
        if len(strides) != outputs:
            raise DetectorError(f"{path}: {outputs} outputs but onboard.strides has {len(strides)}")
    reference = None
    if "onboard.reference" in metadata:
        reference = _json_metadata(metadata, "onboard.reference", path)
    if len(signature.input_shape) != 4:
        raise DetectorError(
            f"{path}: input {signature.input_name!r} is not NCHW: {list(signature.input_shape)}"
        )
    return ModelSpec(
        path=path,
        name=metadata.get("onboard.name", default_name),
        layout=chosen,
        classes=names.names,
        classes_from=names.source,
        channels=str(preprocessing["channels"]),
        input_scale=float(preprocessing["scale"]),
        pad_value=float(preprocessing["pad_value"]),
        mean=_triple(preprocessing.get("mean"), "mean", path),
        std=_triple(preprocessing.get("std"), "std", path),
        padding=_padding(preprocessing.get("pad", "bottom-right"), path),
        input_name=signature.input_name,
        fixed_input_wh=signature.fixed_input_wh,
        dynamic_batch=signature.dynamic_batch,
        strides=strides,
        stride_px=_model_stride(metadata, strides, path),
        reference=reference,
        metadata=metadata,
        output_names=tuple(signature.output_names),
        classes_warning=names.warning,
    )


def model_policy(configured: AdaptiveConfig, spec: ModelSpec) -> AdaptiveConfig:
    """The resize policy for a model: the configured one, with the model's reference.

    A model trained for cars of 450 px² must see cars of 450 px², whatever
    the configuration says; bounds and buckets stay the configuration's
    (they are the deployment's: memory, engines), rounded up to the model's stride
    where it is coarser than the configured one (Ultralytics: 32).
    """
    configured = policy_for_stride(configured, spec.stride_px)
    reference = spec.reference
    if not reference:
        return configured
    return replace(
        configured,
        reference_class=str(reference.get("class", configured.reference_class)),
        reference_length_m=float(reference.get("length_m", configured.reference_length_m)),
        reference_width_m=float(reference.get("width_m", configured.reference_width_m)),
        reference_area_px2=float(reference.get("area_px2", configured.reference_area_px2)),
    )


def warm_up_inputs(spec: ModelSpec, shapes: Sequence[SizeWH], max_batch: int = 1) -> List[Input]:
    """(batch, width, height) of every input a model can meet: ``shapes`` for an adaptive
    model; a fixed-size model has one shape, its own (and, for GSD tiles in one batch,
    its largest batch too: the engine's profile range)."""
    fixed = spec.fixed_input_wh
    wanted = [fixed] if fixed else list(shapes)
    inputs = [(1, w, h) for w, h in (s for s in wanted if s is not None)]
    if fixed and spec.dynamic_batch and max_batch > 1:
        inputs.append((max_batch, fixed[0], fixed[1]))
    return inputs


# -- the layouts -------------------------------------------------------------------------


def _fixed(dim: Dim) -> Optional[int]:
    return dim if isinstance(dim, int) and dim > 0 else None


def layout_class_count(
    layout: str, output_shapes: Sequence[Sequence[Dim]]
) -> Tuple[Optional[int], Optional[str]]:
    """How many classes a model of ``layout`` with these outputs predicts (None: not known
    before it runs), or the one-line reason its outputs do not fit the layout."""
    expected = {
        "onboard": "one [1, 4 + C, H/s, W/s] map per stride",
        "yolov8": "[1, 4 + C, N]",
        "yolov5": "[1, N, 5 + C]",
        "yolox": "[1, N, 5 + C]",
        "yolox-decoded": "[1, N, 5 + C]",
        "efficientdet": "regression [1, N, 4] and classification [1, N, C]",
        "detr": "pred_boxes [1, N, 4] and pred_logits [1, N, C]",
        "nms": "boxes [1, K, 4], scores [1, K], classes [1, K] (and num [1])",
    }[layout]
    shapes = [list(s) for s in output_shapes]
    problem = f"outputs {shapes} do not fit layout {layout} ({expected})"
    if not shapes:
        return None, problem
    if layout == "onboard":
        if any(len(s) != 4 for s in shapes):
            return None, problem
        channels = {_fixed(s[1]) for s in shapes}
        count = channels.pop() if len(channels) == 1 else None
        extra = 4
    elif layout in ("efficientdet", "detr"):
        three_d = [s for s in shapes if len(s) == 3]
        if len(three_d) < 2:
            return None, problem
        others = [s for s in three_d if _fixed(s[2]) != 4] or three_d[1:]
        return _fixed(others[0][2]), None
    elif layout == "nms":
        boxes = [s for s in shapes if len(s) == 3 and _fixed(s[2]) == 4]
        if not boxes or sum(len(s) == 2 for s in shapes) < 2:
            return None, problem
        return None, None  # the classes are numbers in an output: the names say how many
    else:
        if len(shapes[0]) != 3:
            return None, problem
        count, extra = (
            _fixed(shapes[0][1 if layout == "yolov8" else 2]),
            (4 if layout == "yolov8" else 5),
        )
    if count is None:
        return None, None
    if count <= extra:
        return None, problem
    return count - extra, None


def guess_layout(
    output_names: Sequence[str],
    shapes: Sequence[Sequence[Dim]],
    names_count: Optional[int],
    ultralytics: bool = False,
) -> Optional[str]:
    """The layout a model's outputs show, for a model whose metadata does not name one
    (``names_count``: how many class names it carries, e.g. Ultralytics' ``names``;
    ``ultralytics``: exported by the ``ultralytics`` package, whose detection heads are all
    YOLOv8's); None where they could be more than one (a raw YOLOX and a YOLOv5 look
    alike)."""
    names = [n.lower() for n in output_names]
    if any("logit" in n for n in names) and any("box" in n for n in names):
        return "detr"
    if any("num" in n for n in names) and any("box" in n for n in names):
        return "nms"
    if any("regress" in n for n in names) and any("class" in n for n in names):
        return "efficientdet"
    if len(shapes) == 1 and len(shapes[0]) == 3:
        rows, columns = _fixed(shapes[0][1]), _fixed(shapes[0][2])
        if names_count is not None:
            if rows == 4 + names_count:
                return "yolov8"  # [1, 4 + C, N]: Ultralytics' YOLOv8/YOLO11
            if columns == 5 + names_count:
                return "yolov5"  # [1, N, 5 + C] with Ultralytics' names: YOLOv5's export
            if ultralytics and rows is None:
                return "yolov8"  # a dynamic export: the class dimension is symbolic
        elif rows is not None and columns is not None and rows < columns:
            return "yolov8"  # 84 × 8400: more candidates than rows
    return None


def _best_class(boxes_cxcywh: FloatArray, class_scores: FloatArray) -> Detections:
    classes = np.argmax(class_scores, axis=1).astype(np.int64)
    scores = class_scores[np.arange(len(classes)), classes]
    return Detections(cxcywh_to_xyxy(boxes_cxcywh), scores.astype(np.float64), classes)


def decode_yolov8(output: RawArray) -> Detections:
    """``[1, 4 + nc, N]`` → detections, the best class of each candidate."""
    rows = np.asarray(output, dtype=np.float64)[0].T  # N × (4 + nc)
    return _best_class(rows[:, :4], rows[:, 4:])


def decode_yolov5(output: RawArray) -> Detections:
    """``[1, N, 5 + nc]`` → detections; score = objectness × class score."""
    rows = np.asarray(output, dtype=np.float64)[0]
    return _best_class(rows[:, :4], rows[:, 4:5] * rows[:, 5:])


def yolox_grid(
    input_hw: Tuple[int, int], strides: Sequence[int] = (8, 16, 32)
) -> Tuple[FloatArray, FloatArray]:
    """Grid cell origins (N × 2, x y) and their strides (N) in YOLOX's output order."""
    cells, steps = [], []
    for stride in strides:
        rows, cols = input_hw[0] // stride, input_hw[1] // stride
        ys, xs = np.meshgrid(np.arange(rows), np.arange(cols), indexing="ij")
        cells.append(np.stack([xs.ravel(), ys.ravel()], axis=1))
        steps.append(np.full(rows * cols, stride))
    return np.concatenate(cells).astype(np.float64), np.concatenate(steps).astype(np.float64)


def decode_yolox(
    output: RawArray, input_hw: Tuple[int, int], strides: Sequence[int] = (8, 16, 32)
) -> Detections:
    """Raw YOLOX ``[1, N, 5 + nc]`` → detections in input pixels."""
    rows = np.asarray(output, dtype=np.float64)[0]
    cells, steps = yolox_grid(input_hw, strides)
    if len(cells) != len(rows):
        raise ValueError(
            f"YOLOX output has {len(rows)} candidates, but a {input_hw[1]}×{input_hw[0]} input "
            f"over strides {tuple(strides)} has {len(cells)}"
        )
    centres = (rows[:, :2] + cells) * steps[:, None]
    sizes = np.exp(rows[:, 2:4]) * steps[:, None]
    boxes = np.concatenate([centres, sizes], axis=1)
    return _best_class(boxes, rows[:, 4:5] * rows[:, 5:])


def _logit(probability: float) -> float:
    p = min(max(probability, 1e-9), 1.0 - 1e-9)
    return float(np.log(p / (1.0 - p)))


def decode_onboard(
    maps: Sequence[RawArray], strides: Sequence[int], min_score: float = 0.0
) -> Detections:
    """``onboard`` maps → detections in input pixels, the best class of each cell.

    Cells whose best score is below ``min_score`` are dropped before any
    exponential is taken (the threshold is compared in logit space), which
    keeps decoding cheap on large inputs.
    """
    if len(maps) != len(strides):
        raise ValueError(f"{len(maps)} output maps but {len(strides)} strides")
    parts = []
    limit = _logit(min_score) if min_score > 0.0 else -np.inf
    for level_map, stride in zip(maps, strides):
        level = np.asarray(level_map, dtype=np.float64)
        if level.ndim != 4 or level.shape[0] != 1 or level.shape[1] < 5:
            raise ValueError(f"an onboard map is [1, 4 + nc, H, W], got {list(level.shape)}")
        channels = level.shape[1]
        cells = level[0].reshape(channels, -1).T  # (H·W) × (4 + nc)
        best_logit = cells[:, 4:].max(axis=1)
        index = np.flatnonzero(best_logit >= limit)
        rows, cols = np.divmod(index, level.shape[3])
        chosen = cells[index]
        sizes = np.exp(np.clip(chosen[:, 2:4], -LOG_SIZE_LIMIT, LOG_SIZE_LIMIT)) * stride
        centres = np.stack([cols + 0.5 + chosen[:, 0], rows + 0.5 + chosen[:, 1]], axis=1)
        boxes = np.concatenate([centres * stride, sizes], axis=1)
        parts.append(_best_class(boxes, 1.0 / (1.0 + np.exp(-chosen[:, 4:]))))
    return Detections(
        np.concatenate([p.boxes_xyxy for p in parts]).reshape(-1, 4),
        np.concatenate([p.scores for p in parts]),
        np.concatenate([p.classes for p in parts]),
    )


@lru_cache(maxsize=16)
def efficientdet_anchors(
    input_hw: Tuple[int, int],
    strides: Sequence[int] = EFFICIENTDET_STRIDES,
    anchor_scale: float = EFFICIENTDET_ANCHOR_SCALE,
    octaves: Sequence[float] = EFFICIENTDET_OCTAVES,
    ratios: Sequence[Tuple[float, float]] = EFFICIENTDET_RATIOS,
) -> FloatArray:
    """Anchors (N × 4, x1 y1 x2 y2) in EfficientDet's order: level, cell (row-major), anchor."""
    height, width = input_hw
    levels = []
    for stride in strides:
        xs = np.arange(stride / 2.0, width, stride)
        ys = np.arange(stride / 2.0, height, stride)
        cx, cy = np.meshgrid(xs, ys)
        per_anchor = []
        for octave in octaves:
            for ratio_x, ratio_y in ratios:
                half_w = anchor_scale * stride * octave * ratio_x / 2.0
                half_h = anchor_scale * stride * octave * ratio_y / 2.0
                per_anchor.append(
                    np.stack([cx - half_w, cy - half_h, cx + half_w, cy + half_h], axis=-1)
                )
        # cells × anchors × 4: the anchors of one cell are consecutive.
        levels.append(np.stack(per_anchor, axis=2).reshape(-1, 4))
    anchors: FloatArray = np.concatenate(levels).astype(np.float64)
    # Cached per input size (a frame's path asks for it every frame): read-only.
    anchors.flags.writeable = False
    return anchors


def decode_efficientdet(
    regression: RawArray, classification: RawArray, input_hw: Tuple[int, int]
) -> Detections:
    """EfficientDet ``[1, N, 4]`` (dy, dx, dh, dw) and ``[1, N, nc]`` → detections."""
    deltas = np.asarray(regression, dtype=np.float64)[0]
    scores = np.asarray(classification, dtype=np.float64)[0]
    anchors = efficientdet_anchors(input_hw)
    if len(anchors) != len(deltas) or len(deltas) != len(scores):
        raise ValueError(
            f"EfficientDet outputs have {len(deltas)} and {len(scores)} rows, but a "
            f"{input_hw[1]}×{input_hw[0]} input has {len(anchors)} anchors"
        )
    anchor_wh = anchors[:, 2:] - anchors[:, :2]
    anchor_centre = (anchors[:, :2] + anchors[:, 2:]) / 2
    dxdy = deltas[:, [1, 0]]
    dwdh = np.clip(deltas[:, [3, 2]], -LOG_SIZE_LIMIT, LOG_SIZE_LIMIT)
    centres = anchor_centre + dxdy * anchor_wh
    sizes = np.exp(dwdh) * anchor_wh
    return _best_class(np.concatenate([centres, sizes], axis=1), scores)


def _sigmoid(values: FloatArray) -> FloatArray:
    result: FloatArray = 1.0 / (1.0 + np.exp(-np.clip(values, -60.0, 60.0)))
    return result


def decode_detr(boxes: RawArray, logits: RawArray, input_hw: Tuple[int, int]) -> Detections:
    """DETR-style end-to-end outputs (RT-DETR, RF-DETR, D-FINE: ``pred_boxes [1, N, 4]``
    as cx, cy, w, h normalised to 0–1, ``pred_logits [1, N, C]`` before the sigmoid) →
    the best class of each query, in input pixels. No NMS is needed: the model's queries
    do not overlap by design."""
    rows = np.asarray(boxes, dtype=np.float64)[0]
    scores = _sigmoid(np.asarray(logits, dtype=np.float64)[0])
    if rows.ndim != 2 or rows.shape[1] != 4 or len(rows) != len(scores):
        raise ValueError(f"boxes {list(rows.shape)} and logits {list(scores.shape)} disagree")
    height, width = input_hw
    return _best_class(rows * np.array([width, height, width, height], dtype=np.float64), scores)


def decode_nms(
    boxes: RawArray, scores: RawArray, classes: RawArray, count: Optional[RawArray]
) -> Detections:
    """Outputs of a model with NMS in its graph (TensorRT's EfficientNMS, ONNX exports with
    ``nms=True``): ``boxes [1, K, 4]`` x1, y1, x2, y2 in input pixels, ``scores [1, K]``,
    ``classes [1, K]`` and, when present, the number of valid rows ``num [1]`` or
    ``[1, 1]``."""
    rows = np.asarray(boxes, dtype=np.float64).reshape(-1, 4)
    best = np.asarray(scores, dtype=np.float64).reshape(-1)
    labels = np.asarray(classes).reshape(-1)
    if not (len(rows) == len(best) == len(labels)):
        raise ValueError(f"{len(rows)} boxes, {len(best)} scores and {len(labels)} classes")
    valid = len(rows) if count is None else int(np.asarray(count).reshape(-1)[0])
    valid = max(0, min(valid, len(rows)))
    return Detections(rows[:valid], best[:valid], labels[:valid].astype(np.int64))


# -- outputs told apart by name, else by shape -------------------------------------------


def pair_outputs(
    output_names: Sequence[str], outputs: Sequence[RawArray], layout: str, path: str
) -> Tuple[RawArray, RawArray]:
    """(boxes, class scores) of EfficientDet or DETR: by output name (``box``/``regress``
    against ``class``/``score``/``logit``), else the first ``[1, N, 4]`` first."""
    names = [n.lower() for n in output_names]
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
            f"{path}: a {layout} model returns boxes [1, N, 4] and "
            f"class scores [1, N, nc]; got {[list(o.shape) for o in outputs]}"
        )
    others = [o for o in three_d if o is not boxes]
    return boxes, others[0]


def nms_outputs(
    output_names: Sequence[str], outputs: Sequence[RawArray]
) -> Tuple[RawArray, RawArray, RawArray, Optional[RawArray]]:
    """(boxes, scores, classes, count) of a model with NMS in its graph: by output name
    (box, score, class/label, num), else by shape and type."""
    named: Dict[str, RawArray] = {}
    for name, output in zip((n.lower() for n in output_names), outputs):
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


def decode_layout(
    spec: ModelSpec, outputs: Sequence[RawArray], input_wh: SizeWH, min_score: float = 0.0
) -> Detections:
    """One input's outputs → every candidate's best class, in model-input pixels, as the
    spec's layout says (``min_score``: ours drops cells below it before any exponential).
    Outputs that do not fit the layout raise ValueError (or IndexError)."""
    layout = spec.layout
    input_hw = (input_wh[1], input_wh[0])
    if layout == "onboard":
        return decode_onboard(outputs, spec.strides, min_score)
    if layout == "yolov8":
        return decode_yolov8(outputs[0])
    if layout in ("yolov5", "yolox-decoded"):
        # YOLOX exported with its decoding in the graph is YOLOv5's layout.
        return decode_yolov5(outputs[0])
    if layout == "yolox":
        return decode_yolox(outputs[0], input_hw)
    if layout == "detr":
        boxes, logits = pair_outputs(spec.output_names, outputs, layout, spec.path)
        return decode_detr(boxes, logits, input_hw)
    if layout == "nms":
        return decode_nms(*nms_outputs(spec.output_names, outputs))
    regression, classification = pair_outputs(spec.output_names, outputs, layout, spec.path)
    return decode_efficientdet(regression, classification, input_hw)


# -- score thresholds by class -----------------------------------------------------------


def score_filter(
    detections: Detections, threshold: float, per_class: Optional[Sequence[float]] = None
) -> Detections:
    """Keep detections at or above their class's threshold (or the common one)."""
    if per_class is not None:
        limits = np.asarray(per_class, dtype=np.float64)[detections.classes]
    else:
        limits = np.full(len(detections), threshold)
    return detections.take(np.flatnonzero(detections.scores >= limits))


def class_thresholds(
    classes: Sequence[str], mapped: Sequence[Optional[str]], config: DetectorConfig
) -> List[float]:
    """Each class's score threshold: the configured one of its name, else of its mapped
    name, else the common one."""
    by_class = dict(config.class_score_thresholds)
    common = config.score_threshold
    return [by_class.get(name, by_class.get(m or "", common)) for name, m in zip(classes, mapped)]


def unknown_threshold_class(
    thresholds: Sequence[Tuple[str, float]], known: Sequence[str]
) -> Optional[str]:
    """The problem with a per-class threshold table: a name that is no class (of the model,
    or of the service's taxonomy), with a did-you-mean; None when every name is known."""
    for name, _ in thresholds:
        if name not in known:
            return f"class_score_thresholds names {name!r}, no class{did_you_mean(name, known)}"
    return None


def thresholds_problem(config: DetectorConfig, decoders: Sequence[Decoder]) -> Optional[str]:
    """The problem with ``[detector] class_score_thresholds`` for these models: a name that
    none of them has, under its own name or its mapped one; None when there is none."""
    known = sorted(
        {n for d in decoders for n in d.spec.classes}
        | {m for d in decoders for m in d.mapped if m is not None}
    )
    return unknown_threshold_class(config.class_score_thresholds, known)


# -- a model's outputs, whole ------------------------------------------------------------


def nms_groups(names: Sequence[str], merged: Sequence[str]) -> NDArray[np.int64]:
    """Each class's NMS group by its (service) name: the classes named in ``merged`` share
    one, every other class is its own."""
    shared = len(names)
    return np.array([shared if n in merged else i for i, n in enumerate(names)], dtype=np.int64)


class Decoder:
    """A model's outputs → its detections in native pixels: each class at or above its
    threshold, the classes the map drops left out, GSD tiles back on the frame, NMS within
    each class and across the merged ones ([detector] merge_classes). Fixed for the model's
    life (worked out once, not per frame)."""

    def __init__(self, spec: ModelSpec, config: DetectorConfig) -> None:
        """A class map that names a class the model lacks is a DetectorError."""
        self.spec = spec
        self.iou_threshold = config.iou_threshold
        self.score_threshold = config.score_threshold
        class_map = dict(config.class_map) or default_map(spec.classes)
        mapped, problem = map_classes(spec.classes, class_map, config.unmapped == "keep")
        if problem is not None:
            raise DetectorError(f"{spec.path}: [detector] {problem}")
        #: Each model class in the service's taxonomy; None: dropped.
        self.mapped = mapped
        self._mapped_kept = np.array([m is not None for m in mapped], dtype=bool)
        #: Each model class's score threshold (:func:`class_thresholds`).
        self.thresholds = class_thresholds(spec.classes, mapped, config)
        # Ours drops the cells below the lowest before any exponential (decode_onboard).
        self._lowest = min(self.thresholds, default=config.score_threshold)
        self.containment_threshold = config.containment_threshold
        #: Each class's NMS group: the merged classes share one (:func:`nms_groups`).
        self.groups = nms_groups(self.service_classes, config.merge_classes)

    def decode(self, outputs: Sequence[RawArray], plan: ResizePlan) -> Detections:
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
        kept = batched_nms(
            concatenate(found), self.iou_threshold, self.groups, self.containment_threshold
        )
        # A box wholly in the padding maps to nothing in the frame.
        area = (kept.boxes_xyxy[:, 2] - kept.boxes_xyxy[:, 0]) * (
            kept.boxes_xyxy[:, 3] - kept.boxes_xyxy[:, 1]
        )
        return kept.take(np.flatnonzero(area > 0))

    def _decode_item(self, outputs: Sequence[RawArray], plan: ResizePlan) -> Detections:
        """One input's outputs → detections above their thresholds, of mapped classes, in
        model-input pixels."""
        spec = self.spec
        try:
            found = decode_layout(spec, outputs, plan.input_wh, self._lowest)
        except (ValueError, IndexError) as error:
            shapes = [list(o.shape) for o in outputs]
            raise DetectorError(
                f"{spec.path}: outputs {shapes} do not fit layout {spec.layout}: {error}"
            ) from None
        if len(found) and int(found.classes.max()) >= len(spec.classes):
            raise DetectorError(
                f"{spec.path}: the model's output has more classes than the "
                f"{len(spec.classes)} names of its {spec.classes_from}"
            )
        found = score_filter(found, self.score_threshold, self.thresholds)
        return found.take(np.flatnonzero(self._mapped_kept[found.classes]))

    def class_name(self, index: int) -> str:
        """The model's own name of a class."""
        classes = self.spec.classes
        return classes[index] if 0 <= index < len(classes) else str(index)

    def mapped_name(self, index: int) -> str:
        """A class's name in the service's taxonomy (the class map's)."""
        mapped = self.mapped[index] if 0 <= index < len(self.mapped) else None
        return mapped if mapped is not None else self.class_name(index)

    @property
    def service_classes(self) -> Tuple[str, ...]:
        """Every class's name in the service's taxonomy, by class index."""
        return tuple(self.mapped_name(i) for i in range(len(self.spec.classes)))
