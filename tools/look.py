"""How sharp the objects of a class look in the model input, by altitude.

    python3 tools/dev.py tool look --dataset data/synth [--class car] [--every 3]
        [--reference-area-px2 225] [--split train]

The Adaptive Resizer takes scale away; what it leaves is the look. A car
shrunk 10× from a low frame comes out smooth, one shrunk 1.5× from a high
frame keeps the sharp edges, blocks and noise of its native pixels. For
every ``--every``-th nadir image of the rendered world (real ground apart:
its look is the photograph's), each object of ``--class`` is cut from the
model input that training makes of it (:meth:`tools.train.Dataset.load`) and
its edge energy measured: the mean absolute Laplacian of the grey input
inside the box (0–1 scale). Printed by altitude bin: the objects, the mean
edge energy and its ratio to the lowest bin's.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Dict, List, Sequence

import cv2
import numpy as np

from tools import train
from tools.evaluate import ALTITUDE_BINS_M


def edge_energy(dataset: train.Dataset, category: str, every: int = 1) -> Dict[float, List[float]]:
    """Edge energy of each object of ``category`` (boxes of at least 6 × 6 input pixels),
    by the lower bound of its image's altitude bin."""
    index = dataset.classes.index(category)
    found: Dict[float, List[float]] = {low: [] for low, _ in ALTITUDE_BINS_M}
    for image in dataset.images[::every]:
        if image.get("ground") == "real":
            continue
        tensor, _, boxes, classes = dataset.load(image)
        grey = tensor.mean(axis=0)
        laplacian = np.abs(cv2.Laplacian(grey, cv2.CV_32F))
        low = max(lo for lo, _ in ALTITUDE_BINS_M if image["altitude_agl_m"] >= lo)
        for (x0, y0, x1, y1), c in zip(np.round(boxes).astype(int), classes):
            x0, y0 = max(int(x0), 1), max(int(y0), 1)
            if c != index or x1 - x0 < 6 or y1 - y0 < 6:
                continue
            # Inside the box only: the object's own edges, not the edge of the box.
            found[low].append(float(laplacian[y0 + 1 : y1 - 1, x0 + 1 : x1 - 1].mean()))
    return found


def main(argv: Sequence[str]) -> int:
    parser = argparse.ArgumentParser(prog="look", description=__doc__.split("\n")[0])
    parser.add_argument("--dataset", type=Path, required=True)
    parser.add_argument("--class", dest="category", default="car")
    parser.add_argument("--every", type=int, default=3, help="every N-th image")
    parser.add_argument("--reference-area-px2", type=float, default=225.0)
    parser.add_argument("--split", default="train")
    args = parser.parse_args(argv)
    if args.every < 1:
        raise SystemExit(f"look: --every must be >= 1, got {args.every}")
    recipe = train.Recipe(
        "adaptive", train.reference_policy(args.reference_area_px2), (1280, 736), True
    )
    try:
        dataset = train.Dataset(args.dataset, args.split, recipe)
    except train.TrainError as error:
        raise SystemExit(f"look: {error}") from None
    if args.category not in dataset.classes:
        raise SystemExit(f"look: --class must be one of {', '.join(dataset.classes)}")
    found = edge_energy(dataset, args.category, args.every)
    print(f"look: edge energy of {args.category} in the model input, {args.dataset}")
    print("  altitude    objects  edge energy  against the lowest")
    first = None
    for (low, high), values in zip(ALTITUDE_BINS_M, found.values()):
        if not values:
            print(f"  {low:3g}–{high:3g} m  {0:9d}            —")
            continue
        mean = float(np.mean(values))
        first = mean if first is None else first
        print(f"  {low:3g}–{high:3g} m  {len(values):9d}  {mean:11.4f}  {mean / first:16.2f}×")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
