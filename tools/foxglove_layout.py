"""The Foxglove layout in deploy/: the map, the annotated image and the altitude plot.

    python3 tools/dev.py tool foxglove_layout [--check]

Built with Foxglove's own layout types (``foxglove.layouts`` of ``foxglove-sdk``, so
that it is a layout the app imports: *Layouts, Import from file*). The same topics serve a
recorded flight (``onboard sim`` / ``run`` logs, ``onboard replay``) and a live one
(``onboard gcs --vehicle ID --foxglove``): the map follows the vehicle
(``/vehicle/fix``, its ground track ``/vehicle/track``) with the georeferenced detections
(``/detections/fixes``) and the confirmed tracks (``/tracks/geojson``); the image shows
``/camera/image`` with ``/camera/annotations``; the plot draws the height above ground the
service used and its angle from nadir, from ``/onboard/telemetry``. Writes
deploy/foxglove-layout.json; ``--check``: exit 1 if the file is not what it would write.
Needs Python 3.10 or newer (the SDK's).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any, Sequence

ROOT = Path(__file__).resolve().parent.parent
LAYOUT = ROOT / "deploy" / "foxglove-layout.json"


def layout() -> Any:
    import foxglove.layouts as fl  # lazy: Python >= 3.10 with foxglove-sdk only

    map_panel = fl.MapPanel(
        config=fl.MapConfig(follow_topic="/vehicle/fix", layer="satellite", zoom_level=18)
    )
    image_panel = fl.ImagePanel(
        config=fl.ImageConfig(
            image_mode=fl.ImageModeConfig(
                image_topic="/camera/image",
                annotations={"/camera/annotations": fl.ImageAnnotationSettings(visible=True)},
            )
        )
    )
    plot_panel = fl.PlotPanel(
        config=fl.PlotConfig(
            paths=[
                fl.PlotSeries(value="/onboard/telemetry.vehicle.altitude_agl_m"),
                fl.PlotSeries(value="/onboard/telemetry.vehicle.off_nadir_deg"),
            ],
            show_legend=True,
        )
    )
    right = fl.SplitContainer(
        direction="column",
        items=[
            fl.SplitItem(proportion=2, content=image_panel),
            fl.SplitItem(proportion=1, content=plot_panel),
        ],
    )
    return fl.Layout(
        content=fl.SplitContainer(
            direction="row",
            items=[
                fl.SplitItem(proportion=1, content=map_panel),
                fl.SplitItem(proportion=1, content=right),
            ],
        )
    )


def rendered() -> str:
    """The layout file's text: the SDK's JSON, indented for review."""
    return json.dumps(json.loads(layout().to_json()), indent=2) + "\n"


def main(argv: Sequence[str]) -> int:
    parser = argparse.ArgumentParser(prog="foxglove_layout", description=__doc__.split("\n")[0])
    parser.add_argument("--check", action="store_true", help="compare, do not write")
    args = parser.parse_args(argv)
    text = rendered()
    if args.check:
        same = LAYOUT.exists() and LAYOUT.read_text(encoding="utf-8") == text
        print(f"{LAYOUT.relative_to(ROOT)}: {'as built' if same else 'differs'}")
        return 0 if same else 1
    LAYOUT.write_text(text, encoding="utf-8")
    print(f"wrote {LAYOUT.relative_to(ROOT)}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
