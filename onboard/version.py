"""The package's version: one place, read by the build (pyproject.toml) without importing
the package, and by what reports it (``onboard --version``, the ``info`` message)."""

from __future__ import annotations

__version__ = "0.1.0"
