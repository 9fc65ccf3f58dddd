"""The two detector networks (torch and timm, the ``train`` extra): raw maps out.

Both are anchor-free, one prediction per feature-map cell (the model card
says why). Each level returns one map ``[N, 4 + nc, H/s, W/s]``: channels
0–1 the box centre's offset from the cell centre in strides, 2–3 log of the
box width and height in strides, then one class logit per class. Decoding
and NMS are not in the graph: :func:`onboard.core.boxes.decode_onboard` does
both, the same in training evaluation and in the service.

- :class:`BevDetector` — the paper's detector for adaptive resizing: an
  EfficientNet-B0 cut after its first extracted map (stride 8), one head,
  no FPN.
- :class:`FpnDetector` — EfficientNet-B0 with a feature pyramid over
  strides 8, 16 and 32 and the same head shared across its levels.
"""

from __future__ import annotations

from typing import List, Sequence

import timm
import torch
from torch import nn


def _separable(channels: int) -> nn.Sequential:
    """Depthwise 3×3 then pointwise 1×1, batch norm and SiLU (EfficientDet's head unit)."""
    return nn.Sequential(
        nn.Conv2d(channels, channels, 3, padding=1, groups=channels, bias=False),
        nn.Conv2d(channels, channels, 1, bias=False),
        nn.BatchNorm2d(channels),
        nn.SiLU(inplace=True),
    )


class Head(nn.Module):
    """A tower of separable convolutions, then box (4) and class (nc) maps in one tensor."""

    def __init__(self, in_channels: int, width: int, depth: int, num_classes: int) -> None:
        super().__init__()
        self.stem = nn.Sequential(
            nn.Conv2d(in_channels, width, 1, bias=False), nn.BatchNorm2d(width), nn.SiLU(True)
        )
        self.tower = nn.Sequential(*[_separable(width) for _ in range(depth)])
        self.box = nn.Conv2d(width, 4, 3, padding=1)
        self.cls = nn.Conv2d(width, num_classes, 3, padding=1)
        # Focal-loss prior: every cell starts as background with probability 0.99.
        nn.init.constant_(self.cls.bias, -4.595)
        nn.init.zeros_(self.box.weight)
        nn.init.zeros_(self.box.bias)

    def forward(self, features: torch.Tensor) -> torch.Tensor:
        x = self.tower(self.stem(features))
        return torch.cat([self.box(x), self.cls(x)], dim=1)


def _backbone(out_indices: Sequence[int]) -> nn.Module:
    # Random initialisation: no weights can be downloaded, and none are needed
    # for a synthetic domain this small.
    model = timm.create_model(
        "efficientnet_b0", pretrained=False, features_only=True, out_indices=tuple(out_indices)
    )
    # timm builds every stage; the stages after the last map taken are dead
    # weight (for the BEV detector, 3 M of its parameters), so they go.
    model.blocks = model.blocks[: max(model._stage_out_idx)]
    return model


class BevDetector(nn.Module):
    """EfficientNet-B0 up to stride 8 (40 channels), one head: about 0.5 M parameters."""

    strides = (8,)

    def __init__(self, num_classes: int, width: int = 112, depth: int = 3) -> None:
        super().__init__()
        self.backbone = _backbone((2,))
        channels = self.backbone.feature_info.channels()[-1]
        self.head = Head(channels, width, depth, num_classes)

    def forward(self, images: torch.Tensor) -> List[torch.Tensor]:
        return [self.head(self.backbone(images)[-1])]


class FpnDetector(nn.Module):
    """EfficientNet-B0, a top-down FPN over strides 8/16/32, one head shared by the levels."""

    strides = (8, 16, 32)

    def __init__(self, num_classes: int, width: int = 64, depth: int = 3) -> None:
        super().__init__()
        self.backbone = _backbone((2, 3, 4))
        channels = self.backbone.feature_info.channels()
        self.lateral = nn.ModuleList([nn.Conv2d(c, width, 1) for c in channels])
        self.smooth = nn.ModuleList([_separable(width) for _ in channels])
        self.head = Head(width, width, depth, num_classes)

    def forward(self, images: torch.Tensor) -> List[torch.Tensor]:
        features = self.backbone(images)
        laterals = [conv(f) for conv, f in zip(self.lateral, features)]
        for level in range(len(laterals) - 2, -1, -1):
            laterals[level] = laterals[level] + nn.functional.interpolate(
                laterals[level + 1], size=laterals[level].shape[-2:], mode="nearest"
            )
        return [self.head(smooth(x)) for smooth, x in zip(self.smooth, laterals)]


ARCHITECTURES = {"bev": BevDetector, "fpn": FpnDetector}


def build(architecture: str, num_classes: int) -> nn.Module:
    return ARCHITECTURES[architecture](num_classes)


def parameter_count(model: nn.Module) -> int:
    return sum(p.numel() for p in model.parameters())
