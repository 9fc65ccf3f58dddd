"""Readers for the datasets users have on disk, into one COCO-shaped form; filters and splits.

    python3 tools/dev.py tool datasets convert --format visdrone|uavdt|dota|coco --root DIR
        --out annotations.json [--bev-only] [--pseudo-altitude] [--height-split below25]

The one internal form is COCO's dictionary: ``images`` (with optional
``altitude_agl_m``, ``off_nadir_deg``, ``view`` and ``pseudo_altitude_m``),
``annotations`` (``bbox`` [x, y, w, h] in pixels) and ``categories``.

Where each format is specified:

- **VisDrone-DET** — the VisDrone2018/2019-DET toolkit's README
  (github.com/VisDrone/VisDrone2018-DET-toolkit): one ``annotations/<image>.txt``
  per ``images/<image>.jpg``, a line per box:
  ``bbox_left,bbox_top,bbox_width,bbox_height,score,object_category,truncation,occlusion``;
  score 0 marks a region to ignore; categories 0 ignored region, 1 pedestrian,
  2 people, 3 bicycle, 4 car, 5 van, 6 truck, 7 tricycle, 8 awning-tricycle,
  9 bus, 10 motor, 11 others.
- **UAVDT** (benchmark "DET" ground truth, Du et al., ECCV 2018, the dataset's
  readme): ``<seq>/img<frame:06d>.jpg`` and ``<seq>_gt_whole.txt`` with
  ``frame_index,target_id,bbox_left,bbox_top,bbox_width,bbox_height,out_of_view,occlusion,object_category``
  (1 car, 2 truck, 3 bus); ``<seq>_attr.txt`` holds one line of nine 0/1 flags:
  daylight, night, fog, low-alt, medium-alt, high-alt, front-view, side-view,
  bird-view.
- **DOTA** (v1.0/1.5/2.0, the DOTA_devkit's readme and ``dota_utils.parse_dota_poly``):
  ``images/<name>.png`` (or .jpg/.tif) with ``labelTxt/<name>.txt``: optional
  header lines ``imagesource:<source>`` and ``gsd:<metres per pixel>`` (or
  ``gsd:null``), then one object a line,
  ``x1 y1 x2 y2 x3 y3 x4 y4 <category> <difficult>`` (an oriented
  quadrilateral). The box is the quadrilateral's bounds; the GSD becomes the
  image's ``gsd_m_per_px``, its scale (the BEV expert resizes by it).
- **COCO** — cocodataset.org/#format-data; extra image keys pass through.
- **YOLO txt** (darknet, Ultralytics; what people label their own footage with in
  labelImg, CVAT, Roboflow): every image under ``root`` (or ``root/images``) with a
  ``.txt`` of the same stem beside it or in the parallel ``labels`` folder, a line per
  box ``class cx cy w h``, normalised to the image; an image without one holds no
  labelled object. Class names from ``--names FILE``, else ``root``'s ``*.names``,
  ``classes.txt`` or ``data.yaml`` (its ``names:`` list or mapping).
- **Pascal VOC** (the VOC devkit's XML, labelImg's default): one ``.xml`` per image
  (``root/Annotations`` or beside the images), ``<filename>``, ``<size>`` and per
  ``<object>`` its ``<name>`` and ``<bndbox>`` (``xmin ymin xmax ymax``, 1-based
  pixels); ``difficult`` objects are kept out of the truth, as VOC's evaluation does.

:data:`TO_SERVICE` maps each format's category names to the service's
classes (car, van, truck with buses, person), for evaluating our experts.

A malformed line is an error naming the file, the line and what is wrong.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any, Dict, List, Optional, Sequence, Tuple

import cv2

from onboard.config import default_config
from tools.dataset_splits import HEIGHT_SPLITS, height_split, is_birds_eye, pseudo_altitude_m

VISDRONE_CATEGORIES = (
    "ignored",
    "pedestrian",
    "people",
    "bicycle",
    "car",
    "van",
    "truck",
    "tricycle",
    "awning-tricycle",
    "bus",
    "motor",
    "others",
)
UAVDT_CATEGORIES = ("", "car", "truck", "bus")
#: Category names of any format above → the service's classes (others are not ours).
TO_SERVICE = {
    "car": "car",
    "van": "van",
    "truck": "truck",
    "bus": "truck",
    "pedestrian": "person",
    "people": "person",
    "person": "person",
    "small-vehicle": "car",
    "large-vehicle": "truck",
    "minibus": "van",
}
UAVDT_FLAGS = (
    "daylight",
    "night",
    "fog",
    "low-alt",
    "medium-alt",
    "high-alt",
    "front-view",
    "side-view",
    "bird-view",
)

Dataset = Dict[str, Any]


class DatasetError(Exception):
    """A file that is not what its format says; the message names file, line and problem."""


def _numbers(path: Path, line_no: int, line: str, count: int) -> List[int]:
    fields = line.strip().rstrip(",").split(",")
    if len(fields) < count:
        raise DatasetError(
            f"{path}:{line_no}: expected {count} comma-separated fields, got "
            f"{len(fields)}: {line.strip()!r}"
        )
    try:
        return [int(float(f)) for f in fields[:count]]
    except ValueError:
        raise DatasetError(f"{path}:{line_no}: not a number in {line.strip()!r}") from None


def _image_size(path: Path) -> Tuple[int, int]:
    image = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if image is None:
        raise DatasetError(f"{path}: not a readable image")
    return int(image.shape[1]), int(image.shape[0])


def _annotation(
    annotation_id: int, image_id: int, category: int, left: float, top: float, w: float, h: float
) -> Dict[str, Any]:
    """One COCO annotation of a box given by its left, top, width and height."""
    return {
        "id": annotation_id,
        "image_id": image_id,
        "category_id": category,
        "bbox": [left, top, w, h],
        "area": w * h,
        "iscrowd": 0,
    }


def _categories(names: Sequence[str], skip: Sequence[str]) -> List[Dict[str, Any]]:
    return [{"id": i, "name": n} for i, n in enumerate(names) if n and n not in skip]


def read_visdrone(root: Path) -> Dataset:
    """``root/images/*.jpg`` with ``root/annotations/*.txt``."""
    images: List[Dict[str, Any]] = []
    annotations: List[Dict[str, Any]] = []
    for image_path in sorted((root / "images").glob("*.jpg")):
        label_path = root / "annotations" / f"{image_path.stem}.txt"
        if not label_path.exists():
            raise DatasetError(f"{label_path}: missing (every VisDrone image has its .txt)")
        width, height = _image_size(image_path)
        image_id = len(images) + 1
        images.append(
            {
                "id": image_id,
                "file_name": f"images/{image_path.name}",
                "width": width,
                "height": height,
            }
        )
        for line_no, line in enumerate(label_path.read_text().splitlines(), 1):
            if not line.strip():
                continue
            left, top, w, h, score, category, _, _ = _numbers(label_path, line_no, line, 8)
            if not 0 <= category < len(VISDRONE_CATEGORIES):
                raise DatasetError(
                    f"{label_path}:{line_no}: object_category {category} is not "
                    f"0–{len(VISDRONE_CATEGORIES) - 1}"
                )
            if score == 0 or category in (0, 11):
                continue  # ignored regions and "others" are not objects to learn
            annotations.append(
                _annotation(len(annotations) + 1, image_id, category, left, top, w, h)
            )
    return {
        "images": images,
        "annotations": annotations,
        "categories": _categories(VISDRONE_CATEGORIES, ("ignored", "others")),
    }


def read_uavdt(root: Path, gt_root: Optional[Path] = None) -> Dataset:
    """Sequences ``root/<seq>/img*.jpg``; ground truth ``<seq>_gt_whole.txt`` and ``<seq>_attr.txt``
    in ``gt_root`` (default: ``root``)."""
    gt_root = gt_root or root
    images: List[Dict[str, Any]] = []
    annotations: List[Dict[str, Any]] = []
    for sequence in sorted(p for p in root.iterdir() if p.is_dir()):
        gt_path = gt_root / f"{sequence.name}_gt_whole.txt"
        if not gt_path.exists():
            raise DatasetError(f"{gt_path}: missing ground truth for sequence {sequence.name}")
        attributes: Dict[str, Any] = {}
        attr_path = gt_root / f"{sequence.name}_attr.txt"
        if attr_path.exists():
            flags = _numbers(attr_path, 1, attr_path.read_text().splitlines()[0], 9)
            attributes = {name: bool(value) for name, value in zip(UAVDT_FLAGS, flags)}
        view = next((v for v in ("bird", "front", "side") if attributes.get(f"{v}-view")), None)
        frames: Dict[int, int] = {}
        for frame_path in sorted(sequence.glob("img*.jpg")):
            frame = int(frame_path.stem[3:])
            width, height = _image_size(frame_path)
            frames[frame] = len(images) + 1
            record: Dict[str, Any] = {
                "id": len(images) + 1,
                "width": width,
                "height": height,
                "file_name": f"{sequence.name}/{frame_path.name}",
                "sequence": sequence.name,
            }
            if view is not None:
                record["view"] = view
            altitude = next(
                (a for a in ("low", "medium", "high") if attributes.get(f"{a}-alt")), None
            )
            if altitude is not None:
                record["altitude_class"] = altitude
            images.append(record)
        for line_no, line in enumerate(gt_path.read_text().splitlines(), 1):
            if not line.strip():
                continue
            frame, _, left, top, w, h, _, _, category = _numbers(gt_path, line_no, line, 9)
            if frame not in frames:
                raise DatasetError(
                    f"{gt_path}:{line_no}: frame {frame} has no image "
                    f"{sequence.name}/img{frame:06d}.jpg"
                )
            if not 1 <= category <= 3:
                raise DatasetError(f"{gt_path}:{line_no}: object_category {category} is not 1–3")
            annotations.append(
                _annotation(len(annotations) + 1, frames[frame], category, left, top, w, h)
            )
    return {
        "images": images,
        "annotations": annotations,
        "categories": _categories(UAVDT_CATEGORIES, ()),
    }


def read_dota(root: Path) -> Dataset:
    """``root/images/*`` with ``root/labelTxt/*.txt`` (DOTA's oriented quadrilaterals)."""
    images: List[Dict[str, Any]] = []
    annotations: List[Dict[str, Any]] = []
    names: List[str] = []
    paths = sorted(
        p for p in (root / "images").glob("*") if p.suffix.lower() in (".png", ".jpg", ".tif")
    )
    for image_path in paths:
        label_path = root / "labelTxt" / f"{image_path.stem}.txt"
        if not label_path.exists():
            raise DatasetError(f"{label_path}: missing (every DOTA image has its labelTxt)")
        width, height = _image_size(image_path)
        image: Dict[str, Any] = {
            "id": len(images) + 1,
            "file_name": f"images/{image_path.name}",
            "width": width,
            "height": height,
        }
        for line_no, line in enumerate(label_path.read_text().splitlines(), 1):
            text = line.strip()
            if not text or text.startswith("imagesource:"):
                continue
            if text.startswith("gsd:"):
                value = text[len("gsd:") :].strip()
                if value.lower() not in ("", "null", "none"):
                    try:
                        gsd = float(value)
                    except ValueError:
                        raise DatasetError(
                            f"{label_path}:{line_no}: gsd {value!r} is not a number"
                        ) from None
                    if not 0.0 < gsd < 100.0:
                        raise DatasetError(
                            f"{label_path}:{line_no}: gsd {gsd:g} m/px is not plausible"
                        )
                    image["gsd_m_per_px"] = gsd
                continue
            fields = text.split()
            if len(fields) < 9:
                raise DatasetError(
                    f"{label_path}:{line_no}: expected 8 coordinates and a category, got {text!r}"
                )
            try:
                xs = [float(v) for v in fields[0:8:2]]
                ys = [float(v) for v in fields[1:8:2]]
            except ValueError:
                raise DatasetError(f"{label_path}:{line_no}: not a number in {text!r}") from None
            category = fields[8]
            if category not in names:
                names.append(category)
            left, top = max(0.0, min(xs)), max(0.0, min(ys))
            right, bottom = min(float(width), max(xs)), min(float(height), max(ys))
            if right <= left or bottom <= top:
                continue  # outside the image
            annotations.append(
                _annotation(
                    len(annotations) + 1,
                    image["id"],
                    names.index(category) + 1,
                    left,
                    top,
                    right - left,
                    bottom - top,
                )
            )
        images.append(image)
    if not images:
        raise DatasetError(f"{root / 'images'}: no .png, .jpg or .tif images")
    return {
        "images": images,
        "annotations": annotations,
        "categories": [{"id": i + 1, "name": n} for i, n in enumerate(names)],
    }


IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png", ".tif", ".tiff", ".bmp")


def _image_files(root: Path) -> List[Path]:
    folder = root / "images" if (root / "images").is_dir() else root
    return sorted(
        p for p in folder.rglob("*") if p.is_file() and p.suffix.lower() in IMAGE_SUFFIXES
    )


def _add_image(images: List[Dict[str, Any]], path: Path, root: Path) -> Tuple[int, int, int]:
    """Append an image (its size read from the file) to ``images``: its id and size."""
    width, height = _image_size(path)
    image_id = len(images) + 1
    images.append(
        {"id": image_id, "file_name": str(path.relative_to(root)), "width": width, "height": height}
    )
    return image_id, width, height


def yolo_names(root: Path, names: Optional[Path] = None) -> List[str]:
    """The class names of a YOLO set: ``names``, else the set's own file (one a line, or
    data.yaml's ``names``)."""
    candidates = (
        [names]
        if names is not None
        else [
            *sorted(root.glob("*.names")),
            root / "classes.txt",
            root / "data.yaml",
        ]
    )
    for path in candidates:
        if path is None or not path.is_file():
            if names is not None:
                raise DatasetError(f"{names}: no such names file")
            continue
        text = path.read_text(encoding="utf-8", errors="replace")
        if path.suffix in (".yaml", ".yml"):
            return _yaml_names(path, text)
        return [line.strip() for line in text.splitlines() if line.strip()]
    raise DatasetError(
        f"{root}: no class names (give --names FILE, or put a .names, classes.txt or "
        "data.yaml beside the images)"
    )


def _yaml_names(path: Path, text: str) -> List[str]:
    """data.yaml's ``names``: a flow list ``[a, b]``, a block list or a block mapping
    ``0: a`` (without a YAML library: only these three shapes)."""
    lines = text.splitlines()
    for index, line in enumerate(lines):
        if not line.startswith("names:"):
            continue
        rest = line[len("names:") :].strip()
        if rest.startswith("["):
            return [n.strip().strip("'\"") for n in rest.strip("[]").split(",") if n.strip()]
        found: List[str] = []
        for item in lines[index + 1 :]:
            stripped = item.strip()
            if not item.startswith((" ", "\t")) or not stripped:
                break
            value = stripped[1:] if stripped.startswith("-") else stripped.partition(":")[2]
            found.append(value.strip().strip("'\""))
        if found:
            return found
    raise DatasetError(f"{path}: no names list in it")


def read_yolo(root: Path, names: Optional[Path] = None) -> Dataset:
    """A YOLO txt set (see the module's docstring)."""
    classes = yolo_names(root, names)
    images: List[Dict[str, Any]] = []
    annotations: List[Dict[str, Any]] = []
    for path in _image_files(root):
        labels = path.with_suffix(".txt")
        if not labels.is_file() and "images" in path.parts:
            parts = list(path.parts)
            parts[len(parts) - 1 - parts[::-1].index("images")] = "labels"
            labels = Path(*parts).with_suffix(".txt")
        image_id, width, height = _add_image(images, path, root)
        if not labels.is_file():
            continue
        for line_no, line in enumerate(labels.read_text(errors="replace").splitlines(), 1):
            fields = line.split()
            if not fields:
                continue
            if len(fields) < 5:
                raise DatasetError(f"{labels}:{line_no}: expected class cx cy w h, got {line!r}")
            try:
                klass = int(fields[0])
                cx, cy, w, h = (float(f) for f in fields[1:5])
            except ValueError:
                raise DatasetError(f"{labels}:{line_no}: not a number in {line!r}") from None
            if not 0 <= klass < len(classes):
                raise DatasetError(
                    f"{labels}:{line_no}: class {klass} has no name ({len(classes)} names)"
                )
            if not all(0.0 <= v <= 1.0 for v in (cx, cy, w, h)):
                raise DatasetError(f"{labels}:{line_no}: values outside [0, 1] in {line!r}")
            annotations.append(
                _annotation(
                    len(annotations) + 1,
                    image_id,
                    klass,
                    (cx - w / 2) * width,
                    (cy - h / 2) * height,
                    w * width,
                    h * height,
                )
            )
    if not images:
        raise DatasetError(f"{root}: no images ({', '.join(IMAGE_SUFFIXES)})")
    return {
        "images": images,
        "annotations": annotations,
        "categories": [{"id": i, "name": n} for i, n in enumerate(classes)],
    }


def read_voc(root: Path) -> Dataset:
    """A Pascal VOC set (see the module's docstring)."""
    import xml.etree.ElementTree as ElementTree  # lazy: VOC only

    folder = root / "Annotations" if (root / "Annotations").is_dir() else root
    pictures = {p.name: p for p in _image_files(root)}
    if (root / "JPEGImages").is_dir():
        pictures.update({p.name: p for p in _image_files(root / "JPEGImages")})
    names: Dict[str, int] = {}
    images: List[Dict[str, Any]] = []
    annotations: List[Dict[str, Any]] = []
    for xml in sorted(folder.glob("*.xml")):
        try:
            tree = ElementTree.parse(xml).getroot()
        except ElementTree.ParseError as error:
            raise DatasetError(f"{xml}: not XML ({error})") from None
        filename = (tree.findtext("filename") or "").strip()
        path = pictures.get(filename) or next(
            (p for n, p in pictures.items() if Path(n).stem == xml.stem), None
        )
        if path is None:
            raise DatasetError(f"{xml}: its image {filename or xml.stem!r} is not in {root}")
        image_id, width, height = _add_image(images, path, root)
        for index, item in enumerate(tree.findall("object"), 1):
            name = (item.findtext("name") or "").strip()
            box = item.find("bndbox")
            if not name or box is None:
                raise DatasetError(f"{xml}: object {index} has no name or no bndbox")
            if (item.findtext("difficult") or "0").strip() == "1":
                continue
            try:
                x0, y0, x1, y1 = (
                    float(box.findtext(k) or "") for k in ("xmin", "ymin", "xmax", "ymax")
                )
            except ValueError:
                raise DatasetError(
                    f"{xml}: object {index} ({name}): bndbox is not four numbers"
                ) from None
            if not (x1 > x0 and y1 > y0):
                raise DatasetError(f"{xml}: object {index} ({name}): an empty bndbox")
            if x0 < 0 or y0 < 0 or x1 > width + 1 or y1 > height + 1:
                raise DatasetError(
                    f"{xml}: object {index} ({name}): bndbox outside the {width} × {height} image"
                )
            category = names.setdefault(name, len(names))
            # VOC's pixels are 1-based: xmin 1 is the first column's left edge.
            annotations.append(
                _annotation(
                    len(annotations) + 1,
                    image_id,
                    category,
                    x0 - 1,
                    y0 - 1,
                    x1 - x0 + 1,
                    y1 - y0 + 1,
                )
            )
    if not images:
        raise DatasetError(f"{folder}: no .xml annotations")
    return {
        "images": images,
        "annotations": annotations,
        "categories": [{"id": i, "name": n} for n, i in names.items()],
    }


def read_any(
    format_name: str, root: Path, gt_root: Optional[Path] = None, names: Optional[Path] = None
) -> Dataset:
    """One of the formats above, by name."""
    if format_name == "yolo":
        return read_yolo(root, names)
    if format_name == "voc":
        return read_voc(root)
    if format_name == "visdrone":
        return read_visdrone(root)
    if format_name == "uavdt":
        return read_uavdt(root, gt_root)
    if format_name == "dota":
        return read_dota(root)
    if format_name == "coco":
        return read_coco(root)
    raise DatasetError(f"unknown format {format_name!r}; expected one of {FORMATS}")


FORMATS = ("visdrone", "uavdt", "dota", "coco", "yolo", "voc")


def to_service_classes(dataset: Dataset, classes: Sequence[str]) -> Dataset:
    """The dataset with its categories mapped to ``classes`` (ids 1..n in that order).

    Boxes of a category that maps to none of them (a DOTA plane, a VisDrone
    bicycle) are dropped: the experts were not asked to find them.
    """
    target = {name: i + 1 for i, name in enumerate(classes)}
    mapping: Dict[int, int] = {}
    for category in dataset["categories"]:
        name = TO_SERVICE.get(str(category["name"]).lower(), str(category["name"]).lower())
        if name in target:
            mapping[int(category["id"])] = target[name]
    annotations = []
    for a in dataset["annotations"]:
        if int(a["category_id"]) in mapping:
            annotations.append(dict(a, category_id=mapping[int(a["category_id"])]))
    return dict(
        dataset,
        annotations=annotations,
        categories=[{"id": i, "name": n} for n, i in target.items()],
    )


def read_coco(path: Path) -> Dataset:
    try:
        data = json.loads(path.read_text())
    except json.JSONDecodeError as error:
        raise DatasetError(f"{path}: not JSON ({error.msg} at line {error.lineno})") from None
    for key in ("images", "annotations", "categories"):
        if not isinstance(data.get(key), list):
            raise DatasetError(f"{path}: COCO needs a list {key!r}")
    return dict(data)


def bev_only(dataset: Dataset, max_off_nadir_deg: float = 15.0) -> Tuple[Dataset, int]:
    """The bird's-eye-view portion, and how many images could not be judged (kept out)."""
    keep, unknown = [], 0
    for image in dataset["images"]:
        verdict = is_birds_eye(image, max_off_nadir_deg)
        unknown += verdict is None
        if verdict:
            keep.append(image)
    ids = {i["id"] for i in keep}
    return dict(
        dataset,
        images=keep,
        annotations=[a for a in dataset["annotations"] if a["image_id"] in ids],
    ), unknown


def add_pseudo_altitudes(dataset: Dataset, reference_class: str) -> int:
    """Method 2: ``pseudo_altitude_m`` on every image with boxes of the reference class.

    Returns how many images got none (no box of that class: no scale is invented).
    """
    config = default_config()
    category_ids = {c["id"] for c in dataset["categories"] if c["name"] == reference_class}
    if not category_ids:
        raise DatasetError(f"no category named {reference_class!r} in this dataset")
    areas: Dict[int, List[float]] = {}
    for annotation in dataset["annotations"]:
        if annotation["category_id"] in category_ids:
            w, h = annotation["bbox"][2], annotation["bbox"][3]
            areas.setdefault(annotation["image_id"], []).append(float(w * h))
    without = 0
    for image in dataset["images"]:
        altitude = pseudo_altitude_m(
            areas.get(image["id"], []),
            config.adaptive,
            config.camera,
            (image["width"], image["height"]),
        )
        if altitude is None:
            without += 1
            image.pop("pseudo_altitude_m", None)
        else:
            image["pseudo_altitude_m"] = altitude
    return without


def main(argv: Sequence[str]) -> int:
    parser = argparse.ArgumentParser(prog="datasets", description=__doc__.split("\n")[0])
    commands = parser.add_subparsers(dest="command", required=True)
    convert = commands.add_parser("convert", help="read a dataset and write one COCO file")
    convert.add_argument("--format", choices=FORMATS, required=True)
    convert.add_argument(
        "--root",
        type=Path,
        required=True,
        help="the dataset folder (a COCO file for --format coco)",
    )
    convert.add_argument("--gt-root", type=Path, help="UAVDT: where the *_gt_whole.txt are")
    convert.add_argument("--out", type=Path, required=True)
    convert.add_argument("--bev-only", action="store_true")
    convert.add_argument(
        "--pseudo-altitude",
        action="store_true",
        help="method 2: altitudes from the reference class's boxes",
    )
    convert.add_argument("--reference-class", default="car")
    convert.add_argument("--height-split", choices=sorted(HEIGHT_SPLITS))
    args = parser.parse_args(argv)
    try:
        dataset = read_any(args.format, args.root, args.gt_root)
        notes = [f"{len(dataset['images'])} images, {len(dataset['annotations'])} boxes"]
        if args.bev_only:
            dataset, unknown = bev_only(dataset)
            notes.append(
                f"bird's-eye view: {len(dataset['images'])} kept, {unknown} without "
                "view metadata left out"
            )
        if args.pseudo_altitude:
            without = add_pseudo_altitudes(dataset, args.reference_class)
            placed = len(dataset["images"]) - without
            notes.append(
                f"pseudo-altitudes: {placed} images, {without} without a "
                f"{args.reference_class} (no scale invented)"
            )
            for image in dataset["images"]:
                if "altitude_agl_m" not in image and "pseudo_altitude_m" in image:
                    image["altitude_agl_m"] = image["pseudo_altitude_m"]
        if args.height_split:
            kept = height_split(dataset["images"], args.height_split)
            ids = {i["id"] for i in kept}
            dataset = dict(
                dataset,
                images=kept,
                annotations=[a for a in dataset["annotations"] if a["image_id"] in ids],
            )
            notes.append(f"{args.height_split}: {len(kept)} images")
    except DatasetError as error:
        print(f"datasets: {error}", file=sys.stderr)
        return 2
    args.out.write_text(json.dumps(dataset))
    print(f"datasets: {'; '.join(notes)}; written to {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
