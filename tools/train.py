"""Train a detector of ``tools/nets.py`` on a COCO dataset written by ``make_dataset``.

    python3 tools/dev.py tool train --dataset DIR --net bev --out runs/train/bev
        [--resize adaptive|fixed] [--input 1280x736] [--iterations 1500]
        [--max-minutes 45] [--batch 16] [--crop 256] [--reference-area-px2 225]
        [--train-split train] [--eval-split test] [--threads 2] [--seed 0] [--pack]
        [--repeat-threshold T] [--oblique-repeat F]

``--net bev`` (EfficientNet-B0 cut at stride 8, one head) trains by default
on the nadir images only, each resized by the Adaptive Resizer core from its
own altitude (``--resize adaptive``) so that a car covers
``--reference-area-px2`` input pixels; ``--net fpn`` (B0 with a feature
pyramid) trains by default on every image letterboxed to the fixed
``--input`` size. Either net takes either resize (the paper's Table V trains
the FPN net adaptively). Pre-processing is the runtime's own
(:func:`onboard.preprocess.prepare_input`); training samples are
random crops of it, flipped (and, for nadir images, rotated by quarter
turns: the ground has no up). With ``--pack`` (the BEV recipe's) an input
smaller than a crop shares it with the next ones, row by row: a frame flown
low shrinks to a fraction of a crop, and alone it would be mostly black
padding (:func:`packed_crop`).

The loss is anchor-free: every object is assigned to the cells of its level
(by its longer side: < 64 px stride 8, < 128 px stride 16, else stride 32)
whose centres lie inside it within 1.5 strides of its centre, and always to
the cell holding its centre (a 4-px person has no other); a cell claimed by
two objects goes to the smaller. Sigmoid focal loss for the classes over
every cell, GIoU loss for the boxes of the assigned cells; AdamW with warm-up
and cosine decay; the weights kept are an exponential moving average.

Written to ``--out``: ``checkpoint.pt`` (EMA weights and everything the
export needs) and ``train.json`` (the command, losses, time, and the AP50 on
``--eval-split`` through the project's own decoder and pycocotools).
"""

from __future__ import annotations

import argparse
import copy
import dataclasses
import hashlib
import json
import math
import os
import random
import sys
import time
from pathlib import Path
from typing import Any, Dict, Iterator, List, Optional, Sequence, Tuple

import cv2
import numpy as np
import torch
from torch import nn

from onboard.config import default_config
from onboard.core.boxes import batched_nms
from onboard.core.decode import LOG_SIZE_LIMIT, decode_onboard
from onboard.core.resize import (
    boxes_input_to_native,
    boxes_native_to_input,
    plan_for_altitude,
    plan_letterbox,
    policy_target_gsd_m_per_px,
)
from onboard.preprocess import prepare_input
from onboard.sections import AdaptiveConfig, CameraConfig
from onboard.types import ResizePlan
from tools import nets, recorded_command
from tools.dataset_splits import below_altitude_fraction, is_birds_eye, recorded_camera
from tools.evaluate import coco_results, coco_scores

#: Input normalisation of our models: RGB scaled to 0–1, padding black.
INPUT = {"channels": "rgb", "scale": 1.0 / 255.0, "pad_value": 0.0}
#: Objects by their longer side (input pixels) go to these levels, as FCOS does.
LEVEL_RANGES_PX = {8: (0.0, 64.0), 16: (64.0, 128.0), 32: (128.0, math.inf)}
CENTRE_RADIUS_STRIDES = 1.5
BOX_LOSS_WEIGHT = 2.0


class TrainError(Exception):
    """Input training cannot use; the message names it."""


@dataclasses.dataclass(frozen=True)
class Recipe:
    """How images become model inputs: the resize mode, and its parameters."""

    resize: str  # "adaptive" or "fixed"
    policy: AdaptiveConfig
    fixed_input_wh: Tuple[int, int]
    nadir_only: bool

    def plan(self, image: Dict[str, Any]) -> ResizePlan:
        native_wh = (int(image["width"]), int(image["height"]))
        if self.resize == "fixed":
            return plan_letterbox(native_wh, self.fixed_input_wh)
        return plan_for_altitude(
            native_wh, float(image["altitude_agl_m"]), camera_of(image), self.policy
        )


def camera_of(image: Dict[str, Any]) -> CameraConfig:
    """The image's camera (``make_dataset`` records it per image), else the default one."""
    return recorded_camera(default_config().camera, image)


def reference_policy(area_px2: float) -> AdaptiveConfig:
    return dataclasses.replace(default_config().adaptive, reference_area_px2=area_px2)


# -- data ------------------------------------------------------------------------------


class Dataset:
    """One split of a ``make_dataset`` directory, with the recipe's image selection."""

    def __init__(self, root: Path, split: str, recipe: Recipe) -> None:
        path = root / f"{split}.json"
        try:
            raw = path.read_bytes()
        except FileNotFoundError:
            raise TrainError(f"{path}: no such split file (write it with make_dataset)") from None
        self.fingerprint = hashlib.sha256(raw).hexdigest()
        self.coco = json.loads(raw)
        self.root, self.recipe = root, recipe
        self.classes = [c["name"] for c in sorted(self.coco["categories"], key=lambda c: c["id"])]
        images = self.coco["images"]
        if recipe.nadir_only:
            images = [i for i in images if is_birds_eye(i)]
        if recipe.resize == "adaptive":
            missing = [i["file_name"] for i in images if i.get("altitude_agl_m") is None]
            if missing:
                raise TrainError(f"{path}: image {missing[0]} has no altitude_agl_m")
        if not images:
            raise TrainError(f"{path}: no images left for this recipe")
        self.images = images
        self.boxes: Dict[int, List[Tuple[List[float], int]]] = {i["id"]: [] for i in images}
        for a in self.coco["annotations"]:
            if a["image_id"] in self.boxes:
                x, y, w, h = a["bbox"]
                self.boxes[a["image_id"]].append(([x, y, x + w, y + h], a["category_id"] - 1))

    def keep_low(self, fraction: float) -> None:
        """Keep the images below ``fraction`` of the split's altitude range (Height Transfer)."""
        kept = below_altitude_fraction(self.images, fraction)
        if not kept:
            raise TrainError(f"no training image below {fraction:g} of the altitude range")
        self.images = kept
        self.boxes = {i["id"]: self.boxes[i["id"]] for i in kept}

    def keep_random_like_low(self, fraction: float, seed: int, match: str = "images") -> None:
        """Keep a random sample of every altitude, as many images as :meth:`keep_low` would
        (``match="images"``), or as many objects (``match="objects"``: images drawn until
        the sample holds at least as many labelled objects).

        The controls of the height-transfer rows: they tell a loss from fewer
        training images, or fewer objects, apart from a loss from the missing
        altitudes. Below 25 % of the altitudes the images are small (a low frame
        covers little ground), so as many images hold three times the objects.
        """
        low = below_altitude_fraction(self.images, fraction)
        if not low:
            raise TrainError(f"no training image below {fraction:g} of the altitude range")
        rng = random.Random(seed)
        if match == "images":
            kept = rng.sample(self.images, len(low))
        else:
            wanted = sum(len(self.boxes[i["id"]]) for i in low)
            kept, held = [], 0
            for image in rng.sample(self.images, len(self.images)):
                if held >= wanted:
                    break
                kept.append(image)
                held += len(self.boxes[image["id"]])
        self.images = kept
        self.boxes = {i["id"]: self.boxes[i["id"]] for i in kept}

    def objects_by_class(self) -> Dict[str, Dict[str, int]]:
        """The selected images' labelled objects per class: ``whole`` ones, and ``cut`` ones
        whose box touches the frame's edge (a 16-m semitrailer never fits whole in a frame
        flown at 10 m, which covers 14 × 8 m: a low training set holds trucks only cut)."""
        sizes = {i["id"]: (float(i["width"]), float(i["height"])) for i in self.images}
        counts = {name: {"whole": 0, "cut": 0} for name in self.classes}
        for image_id, pairs in self.boxes.items():
            width, height = sizes[image_id]
            for (x0, y0, x1, y1), category in pairs:
                cut = x0 <= 0.5 or y0 <= 0.5 or x1 >= width - 0.5 or y1 >= height - 0.5
                counts[self.classes[category]]["cut" if cut else "whole"] += 1
        return counts

    def class_repeat_factors(self, threshold: float) -> Dict[str, float]:
        """Each class's repeat factor (LVIS's repeat-factor sampling, Gupta et al. 2019):
        a class in a fraction ``f`` of the selected images gets
        ``max(1, sqrt(threshold / f))``. A class rarer than ``threshold`` is seen more
        often, a common one as before: below 25 % of the altitudes trucks are in 9 %
        of the frames (27 % over all altitudes), because a low frame's footprint is
        too small for most of them."""
        present = [{c for _, c in self.boxes[i["id"]]} for i in self.images]
        factors: Dict[str, float] = {}
        for c, name in enumerate(self.classes):
            holding = sum(1 for classes in present if c in classes)
            ratio = threshold * len(self.images) / holding if holding else 1.0
            factors[name] = max(1.0, math.sqrt(ratio))
        return factors

    def repeat_factors(self, threshold: float) -> Dict[int, float]:
        """Each selected image's repeat factor per epoch: the largest of its classes'
        (:meth:`class_repeat_factors`), 1 for an image without objects."""
        per_class = self.class_repeat_factors(threshold)
        return {
            image["id"]: max(
                [per_class[self.classes[c]] for _, c in self.boxes[image["id"]]], default=1.0
            )
            for image in self.images
        }

    def altitude_span_m(self) -> Optional[List[float]]:
        altitudes = [float(i["altitude_agl_m"]) for i in self.images if i.get("altitude_agl_m")]
        return [round(min(altitudes), 2), round(max(altitudes), 2)] if altitudes else None

    def ground_truth(self) -> Dict[str, Any]:
        """The split's COCO dictionary restricted to the selected images."""
        ids = {i["id"] for i in self.images}
        return dict(
            self.coco,
            images=self.images,
            annotations=[a for a in self.coco["annotations"] if a["image_id"] in ids],
        )

    def load(self, image: Dict[str, Any]) -> Tuple[np.ndarray, ResizePlan, np.ndarray, np.ndarray]:
        """(input CHW float32, plan, boxes in input pixels N × 4, classes N)."""
        path = self.root / image["file_name"]
        frame = cv2.imread(str(path), cv2.IMREAD_COLOR)
        if frame is None:
            raise TrainError(f"{path}: cannot be read as an image")
        plan = self.recipe.plan(image)
        tensor = prepare_input(frame, plan, **INPUT)[0]  # type: ignore[arg-type]
        pairs = self.boxes[image["id"]]
        boxes = np.array([b for b, _ in pairs], dtype=np.float64).reshape(-1, 4)
        classes = np.array([c for _, c in pairs], dtype=np.int64)
        return tensor, plan, boxes_native_to_input(boxes, plan), classes


def random_window(
    tensor: np.ndarray,
    boxes: np.ndarray,
    classes: np.ndarray,
    width: int,
    height: int,
    rng: random.Random,
) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A random window of at most ``width`` × ``height`` of the input (smaller where the
    input is), and the boxes cut to it.

    An object keeps its box only when at least 40 % of it stays inside: a
    sliver of a car is not a car.
    """
    _, in_height, in_width = tensor.shape
    x0 = rng.randint(0, max(0, in_width - width))
    y0 = rng.randint(0, max(0, in_height - height))
    part = tensor[:, y0 : y0 + height, x0 : x0 + width]
    limit = np.array([part.shape[2], part.shape[1]] * 2, dtype=np.float64)
    moved: np.ndarray = boxes - np.array([x0, y0, x0, y0], dtype=np.float64)
    clipped: np.ndarray = np.clip(moved, 0, limit)
    area = np.prod(np.clip(moved[:, 2:] - moved[:, :2], 1e-9, None), axis=1)
    kept_area = np.prod(np.clip(clipped[:, 2:] - clipped[:, :2], 0, None), axis=1)
    keep = (kept_area >= 0.4 * area) & ((clipped[:, 2:] - clipped[:, :2]).min(axis=1) >= 1.0)
    return part, clipped[keep], classes[keep]


def random_crop(
    tensor: np.ndarray, boxes: np.ndarray, classes: np.ndarray, crop: int, rng: random.Random
) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A crop × crop window (padded where the input is smaller); boxes cut to it."""
    part, boxes, classes = random_window(tensor, boxes, classes, crop, crop, rng)
    window = np.zeros((3, crop, crop), dtype=np.float32)
    window[:, : part.shape[1], : part.shape[2]] = part
    return window, boxes, classes


#: A packed window leaves no strip narrower than this unfilled (input pixels).
PACK_MIN_STRIP_PX = 32


def packed_crop(
    samples: Iterator[Tuple[np.ndarray, np.ndarray, np.ndarray]], crop: int, rng: random.Random
) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A crop × crop window filled with as many inputs as it takes, row by row.

    A low frame, shrunk to the target GSD, is smaller than a crop (at 30 m a
    1280 × 720 frame becomes 220 × 124 px): padded alone, half the window is
    black, every low frame is seen without neighbours, and the batch-norm
    statistics learn the padding. Packed, the window holds ground only, as a
    high frame's crop does. Each input placed is a random window of what is
    left of the row (the whole input when it fits), and the boxes move with it.
    """
    window = np.zeros((3, crop, crop), dtype=np.float32)
    boxes: List[np.ndarray] = []
    classes: List[np.ndarray] = []
    y = 0
    while crop - y >= PACK_MIN_STRIP_PX:
        x, row_height = 0, 0
        while crop - x >= PACK_MIN_STRIP_PX:
            tensor, its_boxes, its_classes = next(samples)
            part, its_boxes, its_classes = random_window(
                tensor, its_boxes, its_classes, crop - x, crop - y, rng
            )
            _, height, width = part.shape
            window[:, y : y + height, x : x + width] = part
            boxes.append(its_boxes + np.array([x, y, x, y], dtype=np.float64))
            classes.append(its_classes)
            x += width
            row_height = max(row_height, height)
        y += row_height
    return window, np.concatenate(boxes).reshape(-1, 4), np.concatenate(classes)


def augment(
    window: np.ndarray, boxes: np.ndarray, nadir: bool, rng: random.Random
) -> Tuple[np.ndarray, np.ndarray]:
    """Flips (and quarter turns for nadir images) of a square window and its boxes."""
    size = window.shape[2]
    if rng.random() < 0.5:  # mirror left–right
        window = window[:, :, ::-1]
        boxes = np.stack([size - boxes[:, 2], boxes[:, 1], size - boxes[:, 0], boxes[:, 3]], 1)
    if nadir and rng.random() < 0.5:  # mirror top–bottom
        window = window[:, ::-1, :]
        boxes = np.stack([boxes[:, 0], size - boxes[:, 3], boxes[:, 2], size - boxes[:, 1]], 1)
    if nadir and rng.random() < 0.5:  # transpose: with the flips, all eight symmetries
        window = window.transpose(0, 2, 1)
        boxes = boxes[:, [1, 0, 3, 2]]
    return np.ascontiguousarray(window), boxes.reshape(-1, 4)


def degrade(window: np.ndarray, rng: random.Random) -> np.ndarray:
    """The window as another camera, altitude and day might have given it.

    Half the windows lose resolution (shrunk by 1–3× and enlarged back): at
    the top of the altitude range the Adaptive Resizer enlarges a frame whose
    native GSD is coarser than the target's, while low frames are shrunk from
    much finer detail and come out crisp; without this the net learns only
    the crisp look and loses the high altitudes (the paper's Table VI). Then
    every window gets a colour gain per channel (white balance), contrast
    and brightness, and sensor noise. Boxes do not move.
    """
    _, height, width = window.shape
    image = window.transpose(1, 2, 0)
    if rng.random() < 0.5:
        factor = rng.uniform(1.0, 3.0)
        small = (max(1, round(width / factor)), max(1, round(height / factor)))
        image = cv2.resize(image, small, interpolation=cv2.INTER_AREA)
        image = cv2.resize(image, (width, height), interpolation=cv2.INTER_LINEAR)
    gain = np.array([rng.uniform(0.9, 1.1) for _ in range(3)], dtype=np.float32)
    contrast = rng.uniform(0.75, 1.25)
    brightness = rng.uniform(-0.1, 0.1)
    mean = float(image.mean())
    image = (image * gain - mean) * contrast + mean + brightness
    sigma = rng.uniform(0.0, 0.03)
    if sigma > 0.005:
        noise = np.random.default_rng(rng.getrandbits(32)).normal(0.0, sigma, image.shape)
        image = image + noise.astype(np.float32)
    out: np.ndarray = np.clip(image, 0.0, 1.0).transpose(2, 0, 1).astype(np.float32)
    return np.ascontiguousarray(out)


def epoch_order(
    images: Sequence[Dict[str, Any]], factors: Dict[int, float], rng: random.Random
) -> List[Dict[str, Any]]:
    """One epoch's images, shuffled: each ``int(factor)`` times, once more with the
    probability of the factor's fraction (an image without a factor once)."""
    order: List[Dict[str, Any]] = []
    for image in images:
        factor = factors.get(image["id"], 1.0)
        whole = int(factor)
        order.extend([image] * (whole + (rng.random() < factor - whole)))
    rng.shuffle(order)
    return order


def sampling_factors(
    dataset: Dataset, repeat_threshold: float, oblique_repeat: float
) -> Dict[int, float]:
    """Each image's repeat factor per epoch: its classes' (:meth:`Dataset.repeat_factors`,
    1 without a threshold), times ``oblique_repeat`` for an oblique image.

    The baseline expert sees every oblique frame in flight and nadir frames
    only while the altitude is unknown; oblique frames are 30 % of the
    training images and hold most of its hardest objects (more than half of
    their cars under 16 px, √area), so its own recipe shows them more often."""
    factors = dataset.repeat_factors(repeat_threshold) if repeat_threshold > 0.0 else {}
    if oblique_repeat != 1.0:
        for image in dataset.images:
            if is_birds_eye(image) is False:
                factors[image["id"]] = factors.get(image["id"], 1.0) * oblique_repeat
    return factors


def batches(
    dataset: Dataset,
    batch: int,
    crop: int,
    seed: int,
    degrade_fraction: float = 0.0,
    pack: bool = False,
    repeat_threshold: float = 0.0,
    oblique_repeat: float = 1.0,
) -> Iterator[Tuple[torch.Tensor, List[torch.Tensor], List[torch.Tensor]]]:
    """Endless batches of random crops; ``degrade_fraction`` of them through :func:`degrade`;
    with ``pack``, inputs smaller than a crop share it (:func:`packed_crop`); with
    ``repeat_threshold`` > 0, each epoch holds every image as often as
    :meth:`Dataset.repeat_factors` says (the fraction by chance), and an oblique
    image ``oblique_repeat`` times that (:func:`sampling_factors`)."""
    rng = random.Random(seed)
    factors = sampling_factors(dataset, repeat_threshold, oblique_repeat)

    def images() -> Iterator[Dict[str, Any]]:
        while True:
            yield from epoch_order(dataset.images, factors, rng)

    stream = images()

    def samples(nadir: List[bool]) -> Iterator[Tuple[np.ndarray, np.ndarray, np.ndarray]]:
        while True:
            image = next(stream)
            nadir.append(bool(is_birds_eye(image)))
            tensor, _, boxes, classes = dataset.load(image)
            yield tensor, boxes, classes

    while True:
        windows, all_boxes, all_classes = [], [], []
        for _ in range(batch):
            views: List[bool] = []
            source = samples(views)
            if pack:
                window, boxes, classes = packed_crop(source, crop, rng)
            else:
                window, boxes, classes = random_crop(*next(source), crop, rng)
            window, boxes = augment(window, boxes, all(views), rng)
            if degrade_fraction > 0.0 and rng.random() < degrade_fraction:
                window = degrade(window, rng)
            windows.append(window)
            all_boxes.append(torch.as_tensor(boxes, dtype=torch.float32))
            all_classes.append(torch.as_tensor(classes, dtype=torch.int64))
        yield torch.as_tensor(np.stack(windows)), all_boxes, all_classes


# -- loss ------------------------------------------------------------------------------


def assign(
    boxes: torch.Tensor,
    classes: torch.Tensor,
    stride: int,
    grid_hw: Tuple[int, int],
    multi_level: bool,
) -> Tuple[torch.Tensor, torch.Tensor]:
    """Each cell's object: (index into boxes, or −1 for background) and the cell centres."""
    rows, cols = grid_hw
    ys, xs = torch.meshgrid(torch.arange(rows), torch.arange(cols), indexing="ij")
    centres = torch.stack([(xs.reshape(-1) + 0.5) * stride, (ys.reshape(-1) + 0.5) * stride], 1)
    owner = torch.full((rows * cols,), -1, dtype=torch.int64)
    if not len(boxes):
        return owner, centres
    sides = (boxes[:, 2:] - boxes[:, :2]).max(dim=1).values
    low, high = LEVEL_RANGES_PX[stride] if multi_level else (0.0, math.inf)
    on_level = (sides >= low) & (sides < high)
    box_centres = (boxes[:, :2] + boxes[:, 2:]) / 2
    cx, cy = centres[:, 0:1], centres[:, 1:2]
    inside = (cx >= boxes[:, 0]) & (cx <= boxes[:, 2]) & (cy >= boxes[:, 1]) & (cy <= boxes[:, 3])
    radius = CENTRE_RADIUS_STRIDES * stride
    near = ((cx - box_centres[:, 0]).abs() <= radius) & ((cy - box_centres[:, 1]).abs() <= radius)
    claims = inside & near
    centre_cell = (
        (box_centres[:, 1] // stride).clamp(0, rows - 1) * cols
        + (box_centres[:, 0] // stride).clamp(0, cols - 1)
    ).long()
    claims[centre_cell, torch.arange(len(boxes))] = True
    claims &= on_level[None, :]
    areas = torch.prod(boxes[:, 2:] - boxes[:, :2], dim=1)
    cost = torch.where(claims, areas[None, :], torch.full_like(claims, math.inf, dtype=areas.dtype))
    best_cost, best = cost.min(dim=1)
    owner = torch.where(torch.isfinite(best_cost), best, owner)
    return owner, centres


def decode_cells(raw: torch.Tensor, centres: torch.Tensor, stride: int) -> torch.Tensor:
    """Raw box channels (K × 4) of cells with these centres → x1 y1 x2 y2 (the decoder's rule)."""
    centre = centres + raw[:, :2] * stride
    size = torch.exp(raw[:, 2:4].clamp(-LOG_SIZE_LIMIT, LOG_SIZE_LIMIT)) * stride
    return torch.cat([centre - size / 2, centre + size / 2], dim=1)


def giou_loss(predicted: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    lt = torch.max(predicted[:, :2], target[:, :2])
    rb = torch.min(predicted[:, 2:], target[:, 2:])
    inter = (rb - lt).clamp(min=0).prod(dim=1)
    area_p = (predicted[:, 2:] - predicted[:, :2]).clamp(min=0).prod(dim=1)
    area_t = (target[:, 2:] - target[:, :2]).clamp(min=0).prod(dim=1)
    union = area_p + area_t - inter + 1e-9
    hull = torch.max(predicted[:, 2:], target[:, 2:]) - torch.min(predicted[:, :2], target[:, :2])
    hull_area = hull.clamp(min=0).prod(dim=1) + 1e-9
    giou = inter / union - (hull_area - union) / hull_area
    return (1.0 - giou).sum()


def detection_loss(
    outputs: Sequence[torch.Tensor],
    strides: Sequence[int],
    boxes: Sequence[torch.Tensor],
    classes: Sequence[torch.Tensor],
) -> Tuple[torch.Tensor, Dict[str, float]]:
    focal, box, positives = outputs[0].new_zeros(()), outputs[0].new_zeros(()), 0
    multi_level = len(strides) > 1
    for level, stride in zip(outputs, strides):
        batch, channels, rows, cols = level.shape
        cells = level.permute(0, 2, 3, 1).reshape(batch, rows * cols, channels)
        for i in range(batch):
            owner, centres = assign(boxes[i], classes[i], stride, (rows, cols), multi_level)
            target = torch.zeros_like(cells[i, :, 4:])
            positive = owner >= 0
            target[positive, classes[i][owner[positive]]] = 1.0
            logits = cells[i, :, 4:]
            p = torch.sigmoid(logits)
            ce = nn.functional.binary_cross_entropy_with_logits(logits, target, reduction="none")
            p_t = p * target + (1 - p) * (1 - target)
            alpha = 0.25 * target + 0.75 * (1 - target)
            focal = focal + (alpha * (1 - p_t) ** 2 * ce).sum()
            if positive.any():
                predicted = decode_cells(cells[i, positive, :4], centres[positive], stride)
                box = box + giou_loss(predicted, boxes[i][owner[positive]])
                positives += int(positive.sum())
    norm = max(1, positives)
    loss = (focal + BOX_LOSS_WEIGHT * box) / norm
    return loss, {
        "focal": float(focal.detach()) / norm,
        "giou": float(box.detach()) / norm,
        "positives": positives,
    }


# -- evaluation ------------------------------------------------------------------------


@torch.no_grad()
def predict(
    model: nn.Module,
    dataset: Dataset,
    images: Sequence[Dict[str, Any]],
    strides: Sequence[int],
    min_score: float = 0.05,
    iou_threshold: float = 0.5,
) -> List[Dict[str, Any]]:
    """COCO results for the images, through the service's decoder and box mapping."""
    model.eval()
    results: List[Dict[str, Any]] = []
    for image in images:
        tensor, plan, _, _ = dataset.load(image)
        maps = [m.numpy() for m in model(torch.as_tensor(tensor[None]))]
        found = decode_onboard(maps, strides, min_score)
        found = dataclasses.replace(found, boxes_xyxy=boxes_input_to_native(found.boxes_xyxy, plan))
        found = batched_nms(found, iou_threshold)
        results += coco_results(image["id"], found)
    return results


def evaluate(
    model: nn.Module, dataset: Dataset, strides: Sequence[int], limit: Optional[int] = None
) -> Dict[str, float]:
    images = dataset.images[:limit] if limit else dataset.images
    truth = dataset.ground_truth()
    return coco_scores(truth, predict(model, dataset, images, strides), [i["id"] for i in images])


# -- the run ---------------------------------------------------------------------------


def parse_wh(text: str) -> Tuple[int, int]:
    try:
        width, height = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise TrainError(f"--input must be WIDTHxHEIGHT, got {text!r}") from None
    if width % 32 or height % 32:
        raise TrainError(f"--input sides must be multiples of 32 (the deepest stride), got {text}")
    return width, height


def learning_rate(iteration: int, total: int, peak: float, warmup: int) -> float:
    if iteration < warmup:
        return peak * (iteration + 1) / warmup
    progress = (iteration - warmup) / max(1, total - warmup)
    return peak * (0.05 + 0.95 * 0.5 * (1 + math.cos(math.pi * progress)))


def train(args: argparse.Namespace) -> Dict[str, Any]:
    if not 0.0 <= args.repeat_threshold <= 1.0:
        raise TrainError(f"--repeat-threshold {args.repeat_threshold:g}: not between 0 and 1")
    if not 1.0 <= args.oblique_repeat <= 10.0:
        raise TrainError(f"--oblique-repeat {args.oblique_repeat:g}: not between 1 and 10")
    torch.manual_seed(args.seed)
    random.seed(args.seed)
    torch.set_num_threads(args.threads or os.cpu_count() or 1)
    resize = args.resize or nets.ARCHITECTURES[args.net].default_resize
    nadir_only = args.nadir_only if args.nadir_only is not None else resize == "adaptive"
    recipe = Recipe(
        resize, reference_policy(args.reference_area_px2), parse_wh(args.input), nadir_only
    )
    data = Dataset(args.dataset, args.train_split, recipe)
    if args.below_altitude_fraction < 1.0 and args.random_like_below is not None:
        raise TrainError("--below-altitude-fraction and --random-like-below exclude each other")
    if args.below_altitude_fraction < 1.0:
        data.keep_low(args.below_altitude_fraction)
    if args.random_like_below is not None:
        data.keep_random_like_low(args.random_like_below, args.seed, args.random_match)
    pretrained = args.backbone == "lite0" and not args.scratch
    try:
        model = nets.build(args.net, len(data.classes), args.backbone, pretrained)
    except nets.NetError as error:
        raise TrainError(str(error)) from None
    previous: List[Dict[str, Any]] = []
    if args.init:
        # Continue from an earlier run's weights (a fresh optimiser and schedule):
        # how a training is extended without starting again.
        earlier = torch.load(args.init, map_location="cpu", weights_only=False)
        if earlier["record"]["net"] != args.net:
            raise TrainError(
                f"{args.init}: a {earlier['record']['net']} checkpoint, not {args.net}"
            )
        if earlier["record"].get("backbone", "b0") != args.backbone:
            raise TrainError(f"{args.init}: not a {args.backbone} checkpoint")
        model.load_state_dict(earlier["state_dict"])
        previous = [
            *earlier["record"]["training"].get("previous", []),
            earlier["record"]["training"],
        ]
    strides = list(model.strides)
    ema = copy.deepcopy(model).eval()
    optimiser = torch.optim.AdamW(model.parameters(), lr=args.lr, weight_decay=1e-4)
    started = time.monotonic()
    history: List[Dict[str, float]] = []
    stream = batches(
        data,
        args.batch,
        args.crop,
        args.seed,
        args.degrade,
        args.pack,
        args.repeat_threshold,
        args.oblique_repeat,
    )
    iteration = 0
    for iteration in range(args.iterations):
        if time.monotonic() - started > args.max_minutes * 60:
            print(f"train: stopped at --max-minutes {args.max_minutes:g}, iteration {iteration}")
            break
        for group in optimiser.param_groups:
            group["lr"] = learning_rate(iteration, args.iterations, args.lr, args.warmup)
        images, boxes, classes = next(stream)
        model.train()
        loss, parts = detection_loss(model(images), strides, boxes, classes)
        optimiser.zero_grad()
        loss.backward()
        nn.utils.clip_grad_norm_(model.parameters(), 10.0)
        optimiser.step()
        decay = min(args.ema, (1 + iteration) / (10 + iteration))
        with torch.no_grad():
            for e, p in zip(ema.state_dict().values(), model.state_dict().values()):
                if e.dtype.is_floating_point:
                    e.mul_(decay).add_(p.detach(), alpha=1 - decay)
                else:
                    e.copy_(p)
        if iteration % args.log_every == 0 or iteration == args.iterations - 1:
            elapsed = time.monotonic() - started
            history.append(
                {"iteration": iteration, "loss": float(loss.detach()), "seconds": elapsed, **parts}
            )
            print(
                f"train: it {iteration:5d}  loss {float(loss.detach()):.3f}  "
                f"focal {parts['focal']:.3f}  giou {parts['giou']:.3f}  "
                f"pos {parts['positives']:5d}  {elapsed:7.0f} s",
                flush=True,
            )
    seconds = time.monotonic() - started
    evaluation: Dict[str, Any] = {}
    if args.eval_split:
        test = Dataset(args.dataset, args.eval_split, recipe)
        evaluation = {
            "split": args.eval_split,
            "images": len(test.images),
            **evaluate(ema, test, strides, args.eval_limit),
        }
        print(
            f"train: {args.eval_split} AP50 {evaluation['AP50']:.3f}  "
            f"AP70 {evaluation['AP70']:.3f}  mAP {evaluation['mAP']:.3f}"
        )
    policy = recipe.policy
    record = {
        "net": args.net,
        "backbone": args.backbone,
        "pretrained": {
            "package": nets.LITE0_CHECKPOINT[0],
            "file": nets.LITE0_CHECKPOINT[1],
            "sha256": nets.LITE0_CHECKPOINT[2],
        }
        if pretrained
        else None,
        "classes": data.classes,
        "strides": strides,
        "parameters": nets.parameter_count(ema),
        "input": dict(INPUT),
        "resize": resize,
        "fixed_input_wh": list(recipe.fixed_input_wh) if resize == "fixed" else None,
        "reference": {
            "class": policy.reference_class,
            "length_m": policy.reference_length_m,
            "width_m": policy.reference_width_m,
            "area_px2": policy.reference_area_px2,
            "gsd_m_per_px": policy_target_gsd_m_per_px(policy),
        }
        if resize == "adaptive"
        else None,
        "data": {
            "split_file": f"{args.train_split}.json",
            "sha256": data.fingerprint,
            "images": len(data.images),
            "nadir_only": nadir_only,
            "below_altitude_fraction": args.below_altitude_fraction,
            "random_like_below": args.random_like_below,
            "random_match": args.random_match,
            "altitudes_m": data.altitude_span_m(),
            "objects": data.objects_by_class(),
            "dataset_info": data.coco.get("info", {}),
        },
        "training": {
            "iterations": iteration + 1,
            "seconds": round(seconds, 1),
            "threads": torch.get_num_threads(),
            "batch": args.batch,
            "crop": args.crop,
            "degrade": args.degrade,
            "pack": args.pack,
            "repeat_threshold": args.repeat_threshold,
            "repeat_factors": {
                name: round(factor, 3)
                for name, factor in data.class_repeat_factors(args.repeat_threshold).items()
            }
            if args.repeat_threshold > 0.0
            else {},
            "oblique_repeat": args.oblique_repeat,
            "command": recorded_command("tools.train", sys.argv[1:]),
            "torch": torch.__version__,
            "previous": previous,
            "total_iterations": iteration + 1 + sum(p["iterations"] for p in previous),
            "total_seconds": round(seconds + sum(p["seconds"] for p in previous), 1),
        },
        "evaluation": evaluation,
        "history": history,
    }
    args.out.mkdir(parents=True, exist_ok=True)
    torch.save({"state_dict": ema.state_dict(), "record": record}, args.out / "checkpoint.pt")
    (args.out / "train.json").write_text(json.dumps(record, indent=1))
    print(f"train: {iteration + 1} iterations in {seconds:.0f} s; wrote {args.out}/checkpoint.pt")
    return record


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="train", description=__doc__.split("\n")[0])
    parser.add_argument("--dataset", required=True, type=Path)
    parser.add_argument("--net", choices=sorted(nets.ARCHITECTURES), required=True)
    parser.add_argument("--out", required=True, type=Path)
    parser.add_argument("--resize", choices=("adaptive", "fixed"))
    parser.add_argument("--input", default="1280x736", help="fixed input WIDTHxHEIGHT")
    parser.add_argument(
        "--nadir-only",
        action="store_true",
        default=None,
        help="train on nadir images only (the default for --resize adaptive)",
    )
    parser.add_argument(
        "--all-views",
        dest="nadir_only",
        action="store_false",
        default=None,
        help="train on every image, oblique ones too",
    )
    parser.add_argument(
        "--backbone",
        choices=sorted(nets.BACKBONES),
        default="lite0",
        help="lite0: ImageNet-pretrained EfficientNet-Lite0 (the default); b0: from scratch",
    )
    parser.add_argument(
        "--scratch", action="store_true", help="random initialisation for lite0 too"
    )
    parser.add_argument(
        "--below-altitude-fraction",
        type=float,
        default=1.0,
        help="train on the images below this fraction of the altitude range (Table VI)",
    )
    parser.add_argument(
        "--random-like-below",
        type=float,
        metavar="FRACTION",
        help="train on a random sample of every altitude, as many images as "
        "--below-altitude-fraction FRACTION keeps (the control of Table VI)",
    )
    parser.add_argument(
        "--random-match",
        choices=("images", "objects"),
        default="images",
        help="with --random-like-below: as many images (default) or as many labelled "
        "objects as below the fraction",
    )
    parser.add_argument(
        "--reference-area-px2",
        type=float,
        default=225.0,
        help="px² a car covers in the adaptive input (225: the bundled BEV expert's)",
    )
    parser.add_argument("--iterations", type=int, default=1500)
    parser.add_argument("--max-minutes", type=float, default=45.0)
    parser.add_argument("--batch", type=int, default=16)
    parser.add_argument("--crop", type=int, default=256)
    parser.add_argument(
        "--degrade",
        type=float,
        default=0.0,
        help="fraction of crops made blurred, recoloured and noisy (see degrade())",
    )
    parser.add_argument(
        "--pack",
        action="store_true",
        help="fill each crop with as many inputs as fit (low frames shrink below a crop)",
    )
    parser.add_argument(
        "--repeat-threshold",
        type=float,
        default=0.0,
        metavar="T",
        help="repeat-factor sampling: images of a class in fewer than this fraction of "
        "the images are seen more often (0: off)",
    )
    parser.add_argument(
        "--oblique-repeat",
        type=float,
        default=1.0,
        metavar="F",
        help="show each oblique image F times as often (the baseline's domain; 1: as the others)",
    )
    parser.add_argument("--lr", type=float, default=2e-3)
    parser.add_argument("--warmup", type=int, default=50)
    parser.add_argument("--ema", type=float, default=0.995)
    parser.add_argument("--threads", type=int, default=0)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--init", type=Path, help="start from this checkpoint's weights")
    parser.add_argument("--train-split", default="train")
    parser.add_argument("--eval-split", default="test", help="'' for none")
    parser.add_argument("--eval-limit", type=int, default=0, help="0: every image")
    parser.add_argument("--log-every", type=int, default=25)
    return parser


def main(argv: Sequence[str]) -> int:
    args = build_parser().parse_args(argv)
    try:
        train(args)
    except TrainError as error:
        print(f"train: {error}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
