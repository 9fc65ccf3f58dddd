"""Dataset decisions that are pure: bird's-eye-view selection, pseudo-altitudes, height splits.

Operates on plain image records (dicts in COCO's image form, with optional
``altitude_agl_m``, ``off_nadir_deg`` or ``view`` keys) and box areas; the
readers of real dataset files live in ``tools/datasets.py``.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, Dict, List, Mapping, Optional, Sequence, Tuple

from onboard.core.gsd import altitude_agl_m_for_gsd, scale_from_box_areas
from onboard.core.resize import policy_target_gsd_m_per_px
from onboard.sections import AdaptiveConfig, CameraConfig

#: The paper's height-transfer splits: which share of the training images,
#: ordered by altitude, each keeps.
HEIGHT_SPLITS: Dict[str, Tuple[float, float]] = {
    "below25": (0.0, 0.25),
    "below50": (0.0, 0.50),
    "above50": (0.50, 1.0),
    "above75": (0.75, 1.0),
}

Image = Mapping[str, Any]


def is_birds_eye(image: Image, max_off_nadir_deg: float = 15.0) -> Optional[bool]:
    """Whether an image looks straight down: from its off-nadir angle, else its view label.

    None when the image carries neither (VisDrone has no such metadata): it
    cannot be told, and the caller must not guess.
    """
    off_nadir = image.get("off_nadir_deg")
    if off_nadir is not None:
        return float(off_nadir) <= max_off_nadir_deg
    view = image.get("view")
    if view is not None:
        return str(view) == "bird"
    return None


def pseudo_scale(box_areas_px2: Sequence[float], policy: AdaptiveConfig) -> Optional[float]:
    """Method 2: the side-length scale of an image from its reference-class boxes (or None)."""
    return scale_from_box_areas(box_areas_px2, policy.reference_area_px2)


def pseudo_altitude_m(
    box_areas_px2: Sequence[float],
    policy: AdaptiveConfig,
    camera: CameraConfig,
    image_wh: Tuple[int, int],
) -> Optional[float]:
    """The altitude at which the reference boxes would have the reference size.

    The image's GSD is its scale times the target GSD (a scale of 2 means the
    objects are half the reference size, so each pixel sees twice the ground);
    eq. (1) turns that GSD into an altitude for ``camera``. None without boxes
    of the reference class.
    """
    scale = pseudo_scale(box_areas_px2, policy)
    if scale is None:
        return None
    return altitude_agl_m_for_gsd(camera, scale * policy_target_gsd_m_per_px(policy), image_wh)


def height_split(images: Sequence[Image], name: str) -> List[Image]:
    """The training images one height-transfer split keeps (the paper's Height Transfer).

    Images are ordered by ``altitude_agl_m`` (ties by id, so the split is
    deterministic); ``below25`` keeps the lowest quarter, ``above75`` the
    highest, and so on. Images without an altitude cannot be placed and are
    left out; validation images are never split.
    """
    if name not in HEIGHT_SPLITS:
        raise ValueError(f"unknown height split {name!r}; expected one of {sorted(HEIGHT_SPLITS)}")
    placed = sorted(
        (i for i in images if i.get("altitude_agl_m") is not None),
        key=lambda i: (float(i["altitude_agl_m"]), i.get("id", 0)),
    )
    low, high = HEIGHT_SPLITS[name]
    # Floor the start and ceil the end: a small set keeps at least one image.
    start, end = math.floor(low * len(placed)), math.ceil(high * len(placed))
    return list(placed[start:end])


def below_altitude_fraction(images: Sequence[Image], fraction: float) -> List[Image]:
    """The images flown below ``fraction`` of the altitude range (the issue's Table VI).

    The range is the images' own, lowest to highest ``altitude_agl_m``: with
    a set flown 5–120 m, 0.25 keeps those below 33.75 m. Images without an
    altitude are left out; 1.0 keeps every placed image.
    """
    if not 0.0 < fraction <= 1.0:
        raise ValueError(f"altitude fraction must be within (0, 1], got {fraction:g}")
    placed = [i for i in images if i.get("altitude_agl_m") is not None]
    if not placed:
        return []
    altitudes = [float(i["altitude_agl_m"]) for i in placed]
    low, high = min(altitudes), max(altitudes)
    limit = low + fraction * (high - low)
    return [i for i, a in zip(placed, altitudes) if a <= limit]


def recorded_camera(camera: CameraConfig, image: Mapping[str, Any]) -> CameraConfig:
    """``camera`` with what a dataset image records of its own (``make_dataset`` writes
    each image's camera); ``camera`` itself where the image records none."""
    recorded = image.get("camera")
    if not isinstance(recorded, Mapping):
        return camera
    fields = {f.name for f in dataclasses.fields(camera)}
    return dataclasses.replace(camera, **{k: v for k, v in recorded.items() if k in fields})
