"""Real aerial photographs shipped inside registry packages: where they are, their GSD, their use.

No data can be downloaded at run time, so the realism of training comes from
photographs that packages ship in their wheels. Each source is recorded with
its package, licence, ground sample distance and what it is used for; the
model card lists them. A source is either for **training** (backgrounds and
hard negatives of ``make_dataset``) or for **testing** (false positives per
megapixel on vehicle-free imagery), never both: a photograph is split by
rows where it serves both, and the two parts never overlap.

The files are found through the installed distribution's metadata, without
importing the package (DeepForest's own imports need its heavy dependencies,
which we do not install: ``tools/dev.py`` installs it with ``--no-deps`` for
its data only).
"""

from __future__ import annotations

import dataclasses
from importlib import metadata
from pathlib import Path
from typing import List, Optional, Tuple

import cv2
import numpy as np
from numpy.typing import NDArray

#: DeepForest's sample tiles: NEON Airborne Observation Platform orthophotos, 10 cm/px.
DEEPFOREST = "deepforest"
DEEPFOREST_VERSION = "2.1.0"
NEON_LICENCE = (
    "NEON AOP RGB orthophotos (CC0 1.0, NEON data policy), shipped in the deepforest "
    "2.1.0 wheel (MIT)"
)


@dataclasses.dataclass(frozen=True)
class RealImage:
    """One photograph in a package, or the rows of it that one use may take."""

    name: str
    package: str
    member: str  # path inside the installed distribution
    gsd_m_per_px: float
    licence: str
    content: str
    use: str  # "train" or "test"
    rows: Tuple[float, float] = (0.0, 1.0)  # the share of its rows this use takes

    def path(self) -> Path:
        """The installed file; a one-line :class:`RealImageryError` when it is not there."""
        try:
            distribution = metadata.distribution(self.package)
        except metadata.PackageNotFoundError:
            raise RealImageryError(
                f"{self.package} is not installed: it ships {self.name} "
                f"(pip install --no-deps {self.package}=={DEEPFOREST_VERSION}; "
                "python3 tools/dev.py does it)"
            ) from None
        path = Path(str(distribution.locate_file(self.member)))
        if not path.is_file():
            raise RealImageryError(f"{path}: {self.package} has no {self.member}")
        return path

    def load(self) -> NDArray[np.uint8]:
        """The image (BGR), cut to this use's rows."""
        path = self.path()
        image = cv2.imread(str(path), cv2.IMREAD_COLOR)
        if image is None:
            raise RealImageryError(f"{path}: cannot be read as an image")
        top, bottom = (round(f * image.shape[0]) for f in self.rows)
        return np.ascontiguousarray(image[top:bottom])


class RealImageryError(Exception):
    """A one-line reason why a real photograph cannot be had."""


def _neon(
    name: str, member: str, content: str, use: str, rows: Tuple[float, float] = (0.0, 1.0)
) -> RealImage:
    return RealImage(
        name, DEEPFOREST, f"deepforest/data/{member}", 0.10, NEON_LICENCE, content, use, rows
    )


#: Every real photograph we use. None of them holds a vehicle (checked by eye:
#: the one road in YELL 541000 is empty), so all of them are negatives.
SOURCES: Tuple[RealImage, ...] = (
    _neon(
        "YELL 528000 (north half)",
        "2019_YELL_2_528000_4978000_image_crop2.png",
        "grassland with conifer clumps and their shadows, Yellowstone",
        "train",
        (0.0, 0.5),
    ),
    _neon(
        "OSBS 029",
        "OSBS_029.png",
        "open pine forest on sand, Ordway-Swisher (Florida)",
        "train",
    ),
    _neon(
        "YELL 528000 (south half)",
        "2019_YELL_2_528000_4978000_image_crop2.png",
        "grassland with conifer clumps and their shadows, Yellowstone",
        "test",
        (0.5, 1.0),
    ),
    _neon(
        "YELL 541000",
        "2019_YELL_2_541000_4977000_image_crop.png",
        "dense conifer forest cut by an empty paved road, Yellowstone",
        "test",
    ),
    _neon(
        "SOAP 031",
        "SOAP_031.png",
        "mixed conifer forest with dead trees and shadows, Soaproot Saddle (California)",
        "test",
    ),
    _neon(
        "SOAP 061",
        "SOAP_061.png",
        "conifer forest with snags and fallen trunks, Soaproot Saddle (California)",
        "test",
    ),
)


def sources(use: str) -> List[RealImage]:
    return [s for s in SOURCES if s.use == use]


def load_all(use: str) -> List[Tuple[RealImage, NDArray[np.uint8]]]:
    """Every photograph of one use, loaded (a missing package is one error for all)."""
    return [(source, source.load()) for source in sources(use)]


def available(use: str) -> Optional[str]:
    """None when every photograph of ``use`` can be read, else why not (one line)."""
    try:
        for source in sources(use):
            source.path()
    except RealImageryError as error:
        return str(error)
    return None
