"""The detectors bundled with the package (see README.md here: the model card)."""

from __future__ import annotations

from pathlib import Path

#: Expert name → file in this folder.
BUNDLED = {"bev": "bev.onnx", "baseline": "baseline.onnx"}

MODELS_DIR = Path(__file__).resolve().parent


def model_path(expert: str, configured: str = "") -> Path:
    """The configured model file, or the bundled one when none is configured."""
    return Path(configured) if configured else MODELS_DIR / BUNDLED[expert]
