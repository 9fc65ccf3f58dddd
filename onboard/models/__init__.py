"""The detectors bundled with the package (see README.md here: the model card)."""

from __future__ import annotations

from pathlib import Path

#: Expert name → file in this folder.
BUNDLED = {"bev": "bev.onnx", "baseline": "baseline.onnx"}
#: Expert name → its static INT8 twin (``tools/quantize.py``), ``[detector] precision = "int8"``.
BUNDLED_INT8 = {"bev": "bev.int8.onnx", "baseline": "baseline.int8.onnx"}

MODELS_DIR = Path(__file__).resolve().parent


def model_path(expert: str, configured: str = "", precision: str = "fp32") -> Path:
    """The configured model file, or the bundled one of that precision when none is
    configured."""
    if configured:
        return Path(configured)
    return MODELS_DIR / (BUNDLED_INT8 if precision == "int8" else BUNDLED)[expert]
