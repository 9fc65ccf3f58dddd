"""Resize plans: from a frame's GSD to the model input, and boxes both ways.

A plan resizes a frame by one scale (its aspect kept) so that its GSD becomes
the target GSD, then bounds the result (maximum upscale, minimum and maximum
side) and fits it into the model input: each side rounded up to the model
stride and, with size buckets, the longer side moved up to the nearest
bucket. The resized image sits at the top-left corner of the input and the
rest is padding; nothing is ever stretched.

Buckets exist for TensorRT: an engine is built per input shape, and a shape
first seen in flight would stall the detector for seconds. With buckets, a
frame geometry has a small, known set of input shapes
(:func:`bucket_shapes`), all of which can be built and warmed up at start.
"""

from __future__ import annotations

import dataclasses
import math
from typing import List, Optional, Tuple

import numpy as np
from numpy.typing import NDArray

from onboard.core.gsd import ground_sample_distance, target_gsd_m_per_px
from onboard.sections import AdaptiveConfig, CameraConfig
from onboard.types import ResizePlan, SizeWH

FloatArray = NDArray[np.float64]


def policy_target_gsd_m_per_px(policy: AdaptiveConfig) -> float:
    """The policy's target GSD (method 1, from its reference object and area)."""
    return target_gsd_m_per_px(
        policy.reference_length_m, policy.reference_width_m, policy.reference_area_px2
    )


def _round_half_up(value: float) -> int:
    # Python's round() rounds half to even; a plan must not depend on parity.
    return math.floor(value + 0.5)


def _ceil_to_multiple(value: int, multiple: int) -> int:
    return -(-value // multiple) * multiple


#: The most elongated frame planned: the default input bounds' ratio (1536 / 64), so that
#: a plan keeps both; no drone camera takes a longer strip (a line scan's 1 × 100,000 px
#: became an 8 × 1536 input, below any shorter side the network can use).
MAX_ASPECT = 24.0


def frame_problem(native_wh: SizeWH) -> Optional[str]:
    """Why a frame of this size cannot be planned (not positive, or more elongated than
    ``MAX_ASPECT``), or None."""
    width_px, height_px = native_wh
    if width_px <= 0 or height_px <= 0:
        return f"frame size must be positive, got {width_px}×{height_px}"
    if max(width_px, height_px) > MAX_ASPECT * min(width_px, height_px):
        return (
            f"a frame of {width_px}×{height_px} px is more elongated than "
            f"{MAX_ASPECT:g}:1; no plan keeps its shorter side usable"
        )
    return None


def _check_native_wh(native_wh: SizeWH) -> None:
    problem = frame_problem(native_wh)
    if problem is not None:
        raise ValueError(problem)


def _bounded_scale(
    ideal_scale: float, native_wh: SizeWH, policy: AdaptiveConfig
) -> Tuple[float, Optional[str]]:
    """Apply the clamps; later ones take precedence over earlier ones.

    The maximum side is a hard resource limit (memory, time), the minimum side
    one of the network (below it the feature map vanishes), the maximum
    upscale a preference (enlarging adds no information). Only when a frame's
    aspect ratio exceeds max/min side can the last two conflict; then the
    maximum side wins.
    """
    short_px, long_px = sorted(native_wh)
    scale, clamp = ideal_scale, None
    if scale > policy.max_upscale:
        scale, clamp = policy.max_upscale, "max_upscale"
    if short_px * scale < policy.min_input_side_px:
        scale, clamp = policy.min_input_side_px / short_px, "min_side"
    if long_px * scale > policy.max_input_side_px:
        scale, clamp = policy.max_input_side_px / long_px, "max_side"
    return scale, clamp


def _resized_wh(native_wh: SizeWH, scale: float, policy: AdaptiveConfig) -> SizeWH:
    width_px = max(1, _round_half_up(native_wh[0] * scale))
    height_px = max(1, _round_half_up(native_wh[1] * scale))
    # A scale set by the maximum side can land a hair above it in floating
    # point; the bound is exact in pixels.
    if max(width_px, height_px) > policy.max_input_side_px:
        if width_px >= height_px:
            width_px = policy.max_input_side_px
        else:
            height_px = policy.max_input_side_px
    return (width_px, height_px)


def _bucket_input_wh(native_wh: SizeWH, bucket_px: int, stride_px: int) -> SizeWH:
    """The input shape of one bucket: the longer side is the bucket, the shorter
    follows the frame's aspect ratio, rounded up to the stride."""
    width_px, height_px = native_wh
    if width_px >= height_px:
        short_px = math.ceil(bucket_px * height_px / width_px)
        return (bucket_px, _ceil_to_multiple(short_px, stride_px))
    short_px = math.ceil(bucket_px * width_px / height_px)
    return (_ceil_to_multiple(short_px, stride_px), bucket_px)


def _input_wh(
    native_wh: SizeWH, resized_wh: SizeWH, policy: AdaptiveConfig
) -> Tuple[SizeWH, Optional[int]]:
    stride = policy.stride_px
    stride_wh = (
        _ceil_to_multiple(resized_wh[0], stride),
        _ceil_to_multiple(resized_wh[1], stride),
    )
    if not policy.buckets_px:
        return stride_wh, None
    needed_long_px = max(stride_wh)
    bucket_px = next((b for b in policy.buckets_px if b >= needed_long_px), None)
    if bucket_px is None:
        # The configuration guarantees that the largest bucket is the maximum
        # side, so every bounded frame fits; reaching this is a policy that
        # bypassed validation.
        raise ValueError(
            f"no size bucket holds {needed_long_px} px (largest {policy.buckets_px[-1]} px)"
        )
    bucket_wh = _bucket_input_wh(native_wh, bucket_px, stride)
    # Rounding the resized size to whole pixels never exceeds the bucket's
    # shorter side (the shape is a ceiling of the same product); max() keeps
    # that a guarantee rather than an argument.
    return (max(bucket_wh[0], stride_wh[0]), max(bucket_wh[1], stride_wh[1])), bucket_px


def _interpolation(native_wh: SizeWH, resized_wh: SizeWH) -> str:
    if resized_wh == native_wh:
        return "none"
    return "area" if resized_wh[0] * resized_wh[1] < native_wh[0] * native_wh[1] else "linear"


def policy_for_stride(policy: AdaptiveConfig, stride_px: int) -> AdaptiveConfig:
    """The policy for a model whose input sides must be multiples of ``stride_px`` (an
    Ultralytics export's 32): the policy's stride raised to the least common multiple, its
    bounds and buckets rounded up to it (duplicates dropped). Unchanged when the policy's
    stride already is a multiple."""
    if stride_px <= 0 or policy.stride_px % stride_px == 0:
        return policy
    stride = policy.stride_px * stride_px // math.gcd(policy.stride_px, stride_px)
    high = _ceil_to_multiple(policy.max_input_side_px, stride)
    buckets = sorted({min(high, _ceil_to_multiple(b, stride)) for b in policy.buckets_px})
    return dataclasses.replace(
        policy,
        stride_px=stride,
        min_input_side_px=_ceil_to_multiple(policy.min_input_side_px, stride),
        max_input_side_px=high,
        buckets_px=tuple(buckets),
    )


def plan_for_scale(native_wh: SizeWH, ideal_scale: float, policy: AdaptiveConfig) -> ResizePlan:
    """Plan the resize of a frame by a given ideal side-length scale.

    The scale may come from the altitude (:func:`plan_for_altitude`) or, for a
    dataset image, from its boxes (method 2,
    :func:`onboard.core.gsd.scale_from_box_areas`); the plan then records the
    native GSD that scale implies. Raises ValueError for a non-positive size
    or scale.
    """
    _check_native_wh(native_wh)
    if not (math.isfinite(ideal_scale) and ideal_scale > 0.0):
        raise ValueError(f"scale must be > 0, got {ideal_scale!r}")
    target_gsd = policy_target_gsd_m_per_px(policy)
    scale, clamp = _bounded_scale(ideal_scale, native_wh, policy)
    resized_wh = _resized_wh(native_wh, scale, policy)
    input_wh, bucket_px = _input_wh(native_wh, resized_wh, policy)
    return ResizePlan(
        native_wh=(int(native_wh[0]), int(native_wh[1])),
        gsd_native_m_per_px=ideal_scale * target_gsd,
        gsd_target_m_per_px=target_gsd,
        ideal_scale=ideal_scale,
        scale=scale,
        clamp=clamp,
        resized_wh=resized_wh,
        input_wh=input_wh,
        bucket_px=bucket_px,
        interpolation=_interpolation(native_wh, resized_wh),
    )


def plan_for_altitude(
    native_wh: SizeWH, altitude_agl_m: float, camera: CameraConfig, policy: AdaptiveConfig
) -> ResizePlan:
    """Plan the resize of a nadir frame taken ``altitude_agl_m`` above the ground.

    The ideal scale is native GSD / target GSD, with the native GSD of eq. (1)
    for this frame size (geometric mean of the two axes; they agree for square
    pixels, which the configuration checks). Raises ValueError for an
    altitude that is not positive.
    """
    _check_native_wh(native_wh)
    gsd = ground_sample_distance(camera, altitude_agl_m, native_wh).mean_m_per_px
    return plan_for_scale(native_wh, gsd / policy_target_gsd_m_per_px(policy), policy)


def plan_letterbox(native_wh: SizeWH, input_wh: SizeWH) -> ResizePlan:
    """Fit a frame into a fixed model input (the baseline expert, a bring-your-own model).

    The largest scale at which the whole frame fits, aspect kept, padded on the
    right and bottom, as the adaptive plans are. There is no GSD target: the
    GSD fields are NaN.
    """
    _check_native_wh(native_wh)
    if input_wh[0] <= 0 or input_wh[1] <= 0:
        raise ValueError(f"input size must be positive, got {input_wh[0]}×{input_wh[1]}")
    scale = min(input_wh[0] / native_wh[0], input_wh[1] / native_wh[1])
    resized = (
        min(input_wh[0], max(1, _round_half_up(native_wh[0] * scale))),
        min(input_wh[1], max(1, _round_half_up(native_wh[1] * scale))),
    )
    return ResizePlan(
        native_wh=(int(native_wh[0]), int(native_wh[1])),
        gsd_native_m_per_px=math.nan,
        gsd_target_m_per_px=math.nan,
        ideal_scale=scale,
        scale=scale,
        clamp=None,
        resized_wh=resized,
        input_wh=(int(input_wh[0]), int(input_wh[1])),
        bucket_px=None,
        interpolation=_interpolation(native_wh, resized),
    )


def bucket_shapes(native_wh: SizeWH, policy: AdaptiveConfig) -> List[SizeWH]:
    """Every input shape a frame of this size can be given, smallest first.

    Empty without buckets (the shapes then vary with the altitude in steps of
    the stride). With buckets, every plan's ``input_wh`` for this frame size is
    one of these: they are the shapes to build and warm up before flight.
    """
    _check_native_wh(native_wh)
    return [_bucket_input_wh(native_wh, b, policy.stride_px) for b in policy.buckets_px]


def _as_boxes(boxes_xyxy: FloatArray) -> FloatArray:
    boxes = np.asarray(boxes_xyxy, dtype=np.float64)
    if boxes.shape[-1:] != (4,):
        raise ValueError(f"boxes must have shape (..., 4) as x1, y1, x2, y2; got {boxes.shape}")
    return boxes


def _axis_factors(plan: ResizePlan) -> FloatArray:
    scale_x, scale_y = plan.scale_xy
    return np.array([scale_x, scale_y, scale_x, scale_y], dtype=np.float64)


def _offsets(plan: ResizePlan) -> FloatArray:
    x, y = plan.offset_xy
    return np.array([x, y, x, y], dtype=np.float64)


def centred(plan: ResizePlan) -> ResizePlan:
    """The plan with the resized frame in the middle of the model input, the padding shared
    on both sides (for models that learnt so, as Ultralytics' letterbox pads); GSD tiles
    stay as they are."""
    if plan.tiles:
        return plan
    pad_w, pad_h = plan.pad_wh
    return dataclasses.replace(plan, offset_xy=(pad_w // 2, pad_h // 2))


def boxes_native_to_input(boxes_xyxy: FloatArray, plan: ResizePlan) -> FloatArray:
    """Map boxes (x1, y1, x2, y2) from native pixels to model-input pixels.

    Uses the exact per-axis factors after rounding, so that
    :func:`boxes_input_to_native` undoes it to float precision.
    """
    return _as_boxes(boxes_xyxy) * _axis_factors(plan) + _offsets(plan)


def boxes_input_to_native(
    boxes_xyxy: FloatArray, plan: ResizePlan, clip: bool = True
) -> FloatArray:
    """Map boxes (x1, y1, x2, y2) from model-input pixels back to native pixels.

    With ``clip`` (the default) boxes are clipped to the native frame: a model
    may reach into the padding, which shows nothing of the frame.
    """
    native = (_as_boxes(boxes_xyxy) - _offsets(plan)) / _axis_factors(plan)
    if clip:
        width_px, height_px = plan.native_wh
        upper = np.array([width_px, height_px, width_px, height_px], dtype=np.float64)
        native = np.clip(native, 0.0, upper)
    return native


def reference_length_px(plan: ResizePlan, reference_length_m: float) -> float:
    """The reference object's length in model-input pixels under this plan."""
    return reference_length_m / plan.gsd_model_m_per_px


# -- GSD tiles: the method for models whose input shape cannot change ------------------------


def _tile_origins(resized_px: int, tile_px: int, overlap_px: int) -> List[int]:
    """The fewest tile starts covering ``resized_px`` with neighbours overlapping by at least
    ``overlap_px``, spread evenly, the last flush with the end; one at 0 when it fits."""
    if resized_px <= tile_px:
        return [0]
    step = tile_px - overlap_px
    count = 1 + -(-(resized_px - tile_px) // step)
    span = resized_px - tile_px
    return [(span * i) // (count - 1) for i in range(count)]


def tile_origins(
    resized_wh: SizeWH, tile_wh: SizeWH, overlap_px: int
) -> Tuple[Tuple[int, int], ...]:
    """The tiles' top-left corners, row by row, covering ``resized_wh`` with neighbours
    overlapping by at least ``overlap_px``."""
    xs = _tile_origins(resized_wh[0], tile_wh[0], overlap_px)
    ys = _tile_origins(resized_wh[1], tile_wh[1], overlap_px)
    return tuple((x, y) for y in ys for x in xs)


def plan_tiles_for_scale(
    native_wh: SizeWH,
    ideal_scale: float,
    policy: AdaptiveConfig,
    tile_wh: SizeWH,
    max_tiles: int,
) -> ResizePlan:
    """GSD tiles for a fixed-input model: the frame resized to the target GSD (method 1),
    then covered by the fewest ``tile_wh`` tiles that overlap by at least the reference
    object's length (so that every object lies whole in some tile); a resized frame that
    fits one tile is padded, never stretched.

    Clamps: ``max_upscale``, then ``max_tiles`` — the largest scale whose tiles number at
    most ``max_tiles`` (the reference object then smaller than its area). Raises
    ValueError for a non-positive size, scale or tile count.
    """
    _check_native_wh(native_wh)
    if not (math.isfinite(ideal_scale) and ideal_scale > 0.0):
        raise ValueError(f"scale must be > 0, got {ideal_scale!r}")
    if tile_wh[0] <= 0 or tile_wh[1] <= 0 or max_tiles < 1:
        raise ValueError(f"tiles must be positive, got {tile_wh} × {max_tiles}")
    target_gsd = policy_target_gsd_m_per_px(policy)
    native_gsd = ideal_scale * target_gsd

    def layout(scale: float) -> Tuple[SizeWH, Tuple[Tuple[int, int], ...]]:
        resized = (
            max(1, _round_half_up(native_wh[0] * scale)),
            max(1, _round_half_up(native_wh[1] * scale)),
        )
        reference_px = policy.reference_length_m * scale / native_gsd
        # An object longer than half a tile cannot be helped by overlap: cap it there.
        overlap = min(math.ceil(reference_px), min(tile_wh) // 2)
        return resized, tile_origins(resized, tile_wh, overlap)

    scale, clamp = ideal_scale, None
    if scale > policy.max_upscale:
        scale, clamp = policy.max_upscale, "max_upscale"
    resized, tiles = layout(scale)
    if len(tiles) > max_tiles:
        # The tile count grows with the scale: the largest scale that fits, by bisection.
        low, high = 0.0, scale
        for _ in range(40):
            middle = (low + high) / 2
            if len(layout(middle)[1]) <= max_tiles:
                low = middle
            else:
                high = middle
        scale, clamp = low, "max_tiles"
        resized, tiles = layout(scale)
    return ResizePlan(
        native_wh=(int(native_wh[0]), int(native_wh[1])),
        gsd_native_m_per_px=native_gsd,
        gsd_target_m_per_px=target_gsd,
        ideal_scale=ideal_scale,
        scale=scale,
        clamp=clamp,
        resized_wh=resized,
        input_wh=(int(tile_wh[0]), int(tile_wh[1])),
        bucket_px=None,
        interpolation=_interpolation(native_wh, resized),
        tiles=tiles if len(tiles) > 1 else (),
    )


def plan_tiles_for_altitude(
    native_wh: SizeWH,
    altitude_agl_m: float,
    camera: CameraConfig,
    policy: AdaptiveConfig,
    tile_wh: SizeWH,
    max_tiles: int,
) -> ResizePlan:
    """:func:`plan_tiles_for_scale` for a nadir frame taken ``altitude_agl_m`` above ground."""
    _check_native_wh(native_wh)
    gsd = ground_sample_distance(camera, altitude_agl_m, native_wh).mean_m_per_px
    return plan_tiles_for_scale(
        native_wh, gsd / policy_target_gsd_m_per_px(policy), policy, tile_wh, max_tiles
    )


def tile_boxes_to_native(
    boxes_xyxy: FloatArray, plan: ResizePlan, origin: Tuple[int, int]
) -> FloatArray:
    """Boxes in one tile's input pixels → native pixels of the frame (clipped to it)."""
    shifted = _as_boxes(boxes_xyxy) + np.array(
        [origin[0], origin[1], origin[0], origin[1]], dtype=np.float64
    )
    return boxes_input_to_native(shifted, plan)


def cut_by_tile_edge(
    boxes_xyxy: FloatArray, plan: ResizePlan, origin: Tuple[int, int], margin_px: float = 1.0
) -> NDArray[np.bool_]:
    """Which boxes (in one tile's input pixels) touch an edge of the tile that lies inside
    the resized frame: cut there, so a neighbouring tile, overlapping by the reference
    object's length, holds the whole object — these are dropped before the frame's NMS."""
    boxes = _as_boxes(boxes_xyxy)
    tile_w, tile_h = plan.input_wh
    width, height = plan.resized_wh
    x, y = origin
    cut: NDArray[np.bool_] = (
        ((boxes[:, 0] <= margin_px) & (x > 0))
        | ((boxes[:, 1] <= margin_px) & (y > 0))
        | ((boxes[:, 2] >= tile_w - margin_px) & (x + tile_w < width))
        | ((boxes[:, 3] >= tile_h - margin_px) & (y + tile_h < height))
    )
    return cut
