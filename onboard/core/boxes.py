"""Detector outputs to boxes: decoding of the common ONNX layouts, score filters, per-class NMS.

Pure numpy, shared by training evaluation and the service. Boxes are
(x1, y1, x2, y2) in model-input pixels here; :mod:`onboard.core.resize`
takes them back to native pixels.

Layouts (bring your own model):

- ``yolov8`` — Ultralytics YOLOv8/v11 export: ``[1, 4 + nc, N]``, rows
  cx, cy, w, h then one score per class (already sigmoid), no objectness;
- ``yolov5`` — Ultralytics YOLOv5 export: ``[1, N, 5 + nc]``, cx, cy, w, h,
  objectness, class scores (sigmoid applied); score = objectness × class;
- ``yolox`` — YOLOX export without decoding (``decode_in_inference=False``):
  ``[1, N, 5 + nc]`` of raw grid offsets over strides 8, 16, 32 (row-major per
  level), cx = (x + grid_x) · stride, w = exp(w) · stride, scores as yolov5;
- ``efficientdet`` — EfficientDet exports (zylo117/Yet-Another-EfficientDet
  style): ``regression [1, N, 4]`` as (dy, dx, dh, dw) against anchors and
  ``classification [1, N, nc]`` (sigmoid applied); anchors over strides 8 to
  128, scale 4, three octave scales × three aspect ratios per cell, cell by
  cell in row-major order (:func:`efficientdet_anchors`);
- ``onboard`` — our own detectors (``tools/nets.py``): one raw map per
  feature level, ``[1, 4 + nc, H/s, W/s]``: the box centre's offset from the
  cell centre in strides (2), log width and height in strides (2), then class
  logits (sigmoid here, not in the graph). One prediction per cell.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from typing import Any, List, Optional, Sequence, Tuple, Union

import numpy as np
from numpy.typing import NDArray

from onboard.sections import LAYOUTS as _LAYOUTS

FloatArray = NDArray[np.float64]
#: Model outputs as they come: float32 or float64.
RawArray = NDArray[Any]
IntArray = NDArray[np.int64]

#: The layouts decoded here (declared with the configuration, which names them too).
LAYOUTS = _LAYOUTS

#: EfficientDet's anchors (its defaults, as its exports use them).
EFFICIENTDET_STRIDES = (8, 16, 32, 64, 128)
EFFICIENTDET_ANCHOR_SCALE = 4.0
EFFICIENTDET_OCTAVES = (1.0, 2.0 ** (1.0 / 3.0), 2.0 ** (2.0 / 3.0))
EFFICIENTDET_RATIOS = ((1.0, 1.0), (1.4, 0.7), (0.7, 1.4))

#: ``onboard`` layout: log sizes are clamped here before exp, in training and decoding.
LOG_SIZE_LIMIT = 6.0


@dataclass(frozen=True)
class Detections:
    """Boxes (N × 4, x1 y1 x2 y2), their scores (N) and class indices (N)."""

    boxes_xyxy: FloatArray
    scores: FloatArray
    classes: IntArray

    def __len__(self) -> int:
        return len(self.scores)

    def take(self, index: NDArray[np.int64]) -> Detections:
        return Detections(self.boxes_xyxy[index], self.scores[index], self.classes[index])


#: A dimension of an output's shape as onnxruntime reports it: a number, or a symbol.
Dim = Union[int, str, None]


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


def concatenate(parts: Sequence[Detections]) -> Detections:
    """One set of detections from several (the tiles of a frame)."""
    if len(parts) == 1:
        return parts[0]
    return Detections(
        np.concatenate([p.boxes_xyxy for p in parts]).reshape(-1, 4),
        np.concatenate([p.scores for p in parts]),
        np.concatenate([p.classes for p in parts]).astype(np.int64),
    )


def cxcywh_to_xyxy(boxes: FloatArray) -> FloatArray:
    cx, cy, w, h = boxes[:, 0], boxes[:, 1], boxes[:, 2], boxes[:, 3]
    return np.stack([cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2], axis=1)


def iou_matrix(a: FloatArray, b: FloatArray, of_smaller: bool = False) -> FloatArray:
    """Intersection over union of every box of ``a`` with every box of ``b``; with
    ``of_smaller``, over the smaller box's area instead (1 for a box inside another)."""
    return iou_pairs(a[:, None, :], b[None, :, :], of_smaller)


def iou_pairs(a: FloatArray, b: FloatArray, of_smaller: bool = False) -> FloatArray:
    """:func:`iou_matrix` of boxes taken in pairs (``a`` and ``b``: boxes on the last
    axis, the others broadcast against each other)."""
    # np.maximum(x, 0), not np.clip: the same values at a tenth of the call's cost
    # (NMS calls this once a kept box on large inputs).
    area_a = np.maximum(a[..., 2] - a[..., 0], 0.0) * np.maximum(a[..., 3] - a[..., 1], 0.0)
    area_b = np.maximum(b[..., 2] - b[..., 0], 0.0) * np.maximum(b[..., 3] - b[..., 1], 0.0)
    x1 = np.maximum(a[..., 0], b[..., 0])
    y1 = np.maximum(a[..., 1], b[..., 1])
    x2 = np.minimum(a[..., 2], b[..., 2])
    y2 = np.minimum(a[..., 3], b[..., 3])
    inter = np.maximum(x2 - x1, 0.0) * np.maximum(y2 - y1, 0.0)
    union = np.minimum(area_a, area_b) if of_smaller else area_a + area_b - inter
    result: FloatArray = np.where(union > 0, inter / np.where(union > 0, union, 1.0), 0.0)
    return result


def match_boxes(
    boxes_a: FloatArray,
    scores_a: FloatArray,
    classes_a: Sequence[str],
    boxes_b: FloatArray,
    classes_b: Sequence[str],
    min_iou: float = 0.5,
) -> List[Tuple[int, int]]:
    """(index in a, index in b) pairs: greedy, the best-scoring box of ``a`` first, each to
    the unmatched box of ``b`` of the same class it overlaps most, at IoU ≥ ``min_iou``.

    The one matcher: detections against the truth (``onboard bench``, ``onboard sim``)
    and one run against another (``onboard replay --compare``).
    """
    pairs: List[Tuple[int, int]] = []
    if not len(boxes_a) or not len(boxes_b):
        return pairs
    overlaps = iou_matrix(boxes_a, boxes_b)
    same = np.array([[a == b for b in classes_b] for a in classes_a], dtype=bool)
    free = np.ones(len(boxes_b), dtype=bool)
    for index in np.argsort(-np.asarray(scores_a), kind="stable"):
        candidates = np.where(same[index] & free, overlaps[index], 0.0)
        best = int(np.argmax(candidates))
        if candidates[best] >= min_iou:
            free[best] = False
            pairs.append((int(index), best))
    return pairs


#: Up to this many boxes NMS computes the whole IoU matrix (measured twice as fast as a
#: row a kept box at 1,000 boxes, slower at 4,000); beyond, one row a kept box.
NMS_MATRIX_MAX_BOXES = 1024
#: The matrix is computed in blocks of rows, each of the IoU's float64 temporaries at most
#: this large: N × N at once made a dozen of 8 MB alive together (a 64 MB peak at 1,000
#: boxes, a frame's worth of candidates). Half the service's mmap threshold (256 KiB,
#: onboard.adapters.allocator), so that they come from the heap and are reused, not
#: mapped and faulted in anew: at 1,000 boxes 12 ms instead of 40 (whole) or 80 (blocks
#: of 0.5 MB), with a 2 MB peak.
NMS_BLOCK_BYTES = 128 * 1024


def nms(boxes_xyxy: FloatArray, scores: FloatArray, iou_threshold: float) -> IntArray:
    """Greedy non-maximum suppression: indices kept, highest score first.

    A box is suppressed when its IoU with a kept, higher-scoring box exceeds
    ``iou_threshold``. Ties in score keep the lower index (stable order).
    """
    order = np.argsort(-scores, kind="stable")
    if order.size <= NMS_MATRIX_MAX_BOXES:
        # Every pair's overlap at once, then the greedy pass over rows of booleans:
        # one IoU computation instead of one a kept box.
        ordered = boxes_xyxy[order]
        suppresses = np.empty((order.size, order.size), dtype=bool)
        step = max(1, NMS_BLOCK_BYTES // (8 * order.size))
        for start in range(0, order.size, step):
            rows = slice(start, start + step)
            np.greater(iou_matrix(ordered[rows], ordered), iou_threshold, out=suppresses[rows])
        suppressed = np.zeros(order.size, dtype=bool)
        kept = []
        for index in range(order.size):
            if not suppressed[index]:
                kept.append(index)
                suppressed |= suppresses[index]
        return np.asarray(order[kept], dtype=np.int64)
    keep = []
    while order.size:
        best = order[0]
        keep.append(best)
        if order.size == 1:
            break
        overlaps = iou_matrix(boxes_xyxy[best : best + 1], boxes_xyxy[order[1:]])[0]
        order = order[1:][overlaps <= iou_threshold]
    return np.array(keep, dtype=np.int64)


def batched_nms(detections: Detections, iou_threshold: float) -> Detections:
    """NMS within each class: a car never suppresses a person."""
    if not len(detections):
        return detections
    kept = [
        np.flatnonzero(detections.classes == c)[
            nms(
                detections.boxes_xyxy[detections.classes == c],
                detections.scores[detections.classes == c],
                iou_threshold,
            )
        ]
        for c in np.unique(detections.classes)
    ]
    index = np.concatenate(kept)
    index = index[np.argsort(-detections.scores[index], kind="stable")]
    return detections.take(index)


def score_filter(
    detections: Detections, threshold: float, per_class: Optional[Sequence[float]] = None
) -> Detections:
    """Keep detections at or above their class's threshold (or the common one)."""
    if per_class is not None:
        limits = np.asarray(per_class, dtype=np.float64)[detections.classes]
    else:
        limits = np.full(len(detections), threshold)
    return detections.take(np.flatnonzero(detections.scores >= limits))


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
