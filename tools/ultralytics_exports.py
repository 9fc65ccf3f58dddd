"""Real Ultralytics exports for the tests: YOLOv8n and YOLO11n built from their YAML (no
weights downloaded: random initialisation) and exported to ONNX by the ``ultralytics``
package itself, with its own metadata.

    python -m tools.ultralytics_exports OUT_DIR

Runs in an environment that has ``ultralytics`` (AGPL-3.0: a test tool, never a runtime
dependency of onboard; ``tools/dev.py check`` keeps one in ``.venv-ultralytics``, on
Python 3.10 or newer). Writes, from one model each so that the weights agree:

    yolov8n-320.onnx      fixed 1 × 3 × 320 × 320
    yolov8n-dynamic.onnx  dynamic batch, height and width
    yolo11n-320.onnx      fixed 1 × 3 × 320 × 320

and ``exports.json`` (the versions that made them). The weights are random: tests check
layouts, names, shapes, plans, tiles and round trips, not accuracy.
"""

from __future__ import annotations

import json
import os
import shutil
import sys
import tempfile
from pathlib import Path
from typing import Any, Dict, Sequence, Tuple

#: (file, model YAML, dynamic) of every export.
EXPORTS: Tuple[Tuple[str, str, bool], ...] = (
    ("yolov8n-320.onnx", "yolov8n.yaml", False),
    ("yolov8n-dynamic.onnx", "yolov8n.yaml", True),
    ("yolo11n-320.onnx", "yolo11n.yaml", False),
)
IMGSZ = 320


def export_all(out_dir: Path) -> Dict[str, str]:
    """Every export into ``out_dir``; returns file → the YAML it was built from."""
    os.environ.setdefault("YOLO_OFFLINE", "1")  # no checks, no downloads
    import torch
    from ultralytics import YOLO

    torch.manual_seed(0)
    out_dir.mkdir(parents=True, exist_ok=True)
    models: Dict[str, Any] = {}
    made: Dict[str, str] = {}
    for name, yaml, dynamic in EXPORTS:
        model = models.setdefault(yaml, YOLO(yaml))
        with tempfile.TemporaryDirectory() as work:
            # The exporter writes beside the model's file: a folder of our own each time.
            previous = os.getcwd()
            os.chdir(work)
            try:
                written = model.export(
                    format="onnx", imgsz=IMGSZ, dynamic=dynamic, simplify=False, verbose=False
                )
                shutil.move(str(Path(work) / written), str(out_dir / name))
            finally:
                os.chdir(previous)
        made[name] = yaml
    return made


def main(argv: Sequence[str]) -> int:
    if len(argv) != 1:
        print("usage: python -m tools.ultralytics_exports OUT_DIR", file=sys.stderr)
        return 2
    out_dir = Path(argv[0])
    made = export_all(out_dir)
    import ultralytics

    record = {"ultralytics": ultralytics.__version__, "imgsz": IMGSZ, "exports": made}
    (out_dir / "exports.json").write_text(json.dumps(record, indent=2) + "\n")
    print(f"ultralytics_exports: {len(made)} exports in {out_dir}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
