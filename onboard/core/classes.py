"""Class names from the model, never assumed; the map from a model's classes to the service's.

A model's classes come, in order, from our metadata (``onboard.classes``), the
``names`` Ultralytics writes into its exports, a labels file named in the
configuration, and otherwise ``class_0 … class_N-1`` (with a warning); the
count is the model's own, read from its output, and must agree with the names.
The class map takes a model's class (COCO's ``bus``) to the service's
taxonomy (``truck``); classes it does not name are kept as themselves or
dropped. A COCO model with no map of its own gets :data:`COCO_MAP`.

Pure: names and counts in, names and problems out.
"""

from __future__ import annotations

import difflib
from dataclasses import dataclass
from typing import Dict, Mapping, Optional, Sequence, Tuple

#: The 80 classes of COCO in the order detectors trained on it number them.
# fmt: off
COCO_CLASSES: Tuple[str, ...] = (
    "person", "bicycle", "car", "motorcycle", "airplane", "bus", "train", "truck", "boat",
    "traffic light", "fire hydrant", "stop sign", "parking meter", "bench", "bird", "cat", "dog",
    "horse", "sheep", "cow", "elephant", "bear", "zebra", "giraffe", "backpack", "umbrella",
    "handbag", "tie", "suitcase", "frisbee", "skis", "snowboard", "sports ball", "kite",
    "baseball bat", "baseball glove", "skateboard", "surfboard", "tennis racket", "bottle",
    "wine glass", "cup", "fork", "knife", "spoon", "bowl", "banana", "apple", "sandwich",
    "orange", "broccoli", "carrot", "hot dog", "pizza", "donut", "cake", "chair", "couch",
    "potted plant", "bed", "dining table", "toilet", "tv", "laptop", "mouse", "remote",
    "keyboard", "cell phone", "microwave", "oven", "toaster", "sink", "refrigerator", "book",
    "clock", "vase", "scissors", "teddy bear", "hair drier", "toothbrush",
)
# fmt: on

#: The service's vehicle classes: one object may be called any of them from frame to frame
#: (a van is a larger car), and what a false vehicle on vehicle-free ground is counted as.
VEHICLE_CLASSES: Tuple[str, ...] = ("car", "van", "truck")

#: COCO's road users in the service's taxonomy (car, van, truck, person).
COCO_MAP: Dict[str, str] = {
    "car": "car",
    "motorcycle": "car",
    "truck": "truck",
    "bus": "truck",
    "person": "person",
}


@dataclass(frozen=True)
class ClassNames:
    """A model's class names, where they came from, and what to warn about."""

    names: Tuple[str, ...]
    #: "metadata onboard.classes", "metadata names", "labels file F" or "placeholders".
    source: str
    warning: Optional[str] = None


def resolve_class_names(
    candidates: Sequence[Tuple[str, Optional[Sequence[str]]]], count: Optional[int]
) -> Tuple[Optional[ClassNames], Optional[str]]:
    """The first ``(source, names)`` candidate that has names, checked against the model's
    class ``count`` (None: not known from the outputs); without names, placeholders.

    Returns (names, None), or (None, the one-line problem).
    """
    for source, names in candidates:
        if names is None:
            continue
        if not names:
            return None, f"{source} lists no class names"
        if count is not None and len(names) != count:
            return None, (f"the model's output has {count} classes but {source} names {len(names)}")
        return ClassNames(tuple(names), source), None
    if count is None:
        return None, "the model names no classes and its output does not say how many"
    placeholders = tuple(f"class_{i}" for i in range(count))
    warning = (
        f"the model names none of its {count} classes: class_0 … class_{count - 1} "
        "(give [detector] labels_file)"
    )
    return ClassNames(placeholders, "placeholders", warning), None


def parse_labels(text: str) -> Tuple[str, ...]:
    """A labels file: one class name a line, in class order; blank lines and ``#`` comments
    are skipped, surrounding spaces stripped."""
    names = []
    for line in text.splitlines():
        name = line.split("#", 1)[0].strip()
        if name:
            names.append(name)
    return tuple(names)


def default_map(names: Sequence[str]) -> Dict[str, str]:
    """The map a model gets when the configuration gives none: COCO's for a COCO model."""
    return dict(COCO_MAP) if tuple(names) == COCO_CLASSES else {}


def map_classes(
    names: Sequence[str], class_map: Mapping[str, str], keep_unmapped: bool
) -> Tuple[Tuple[Optional[str], ...], Optional[str]]:
    """Each model class's name in the service's taxonomy (None: dropped), or the problem
    with the map: a key that is no class of the model (with a did-you-mean)."""
    for key in class_map:
        if key not in names:
            return (), f"class_map names {key!r}, no class of the model{did_you_mean(key, names)}"
    if not class_map:
        return tuple(names), None
    mapped = tuple(class_map.get(n, n if keep_unmapped else None) for n in names)
    return mapped, None


def did_you_mean(name: str, known: Sequence[str]) -> str:
    close = difflib.get_close_matches(name, list(known), n=1, cutoff=0.6)
    return f" (did you mean {close[0]!r}?)" if close else ""
