"""Does a change leave replays as they were? One flight log replayed by the code of a
base revision and by this checkout, every message of the two new logs compared.

    python -m tools.replay_identity LOG.mcap --base REV [--config F]

The base revision is checked out beside this one (``git worktree``, removed after) and
run with this checkout's environment (its dependencies must be the same). The messages
compared are those a replay makes from the log alone — detections, tracks, the state of
each frame, the image annotations, the positions and the map layer — in full, but for
what the machine's clock decides: the latencies (``latency_ms``) and Foxglove's
timestamps (the flight's wall clock now; the replay's, in revisions before). ``status``
and ``telemetry`` come on the log's time but read the link's counters as far as it has
been played, and are not compared. Prints what agreed, or the
first difference on each channel; exit 1 when they differ.

Replaying a log recorded with ``[recorder] image_format = "png"`` compares the
detections of the flight's own pixels.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any, Dict, List, Optional, Sequence, Tuple

from mcap.reader import make_reader

from tools import ROOT

#: What a replay makes of a log alone, deterministically.
CHANNELS = (
    "/onboard/detections",
    "/onboard/tracks",
    "/onboard/frame_state",
    "/camera/annotations",
    "/vehicle/fix",
    "/detections/fixes",
    "/tracks/geojson",
)
#: Fields the machine's clock decides: left out of the comparison.
CLOCK_FIELDS = ("latency_ms", "timestamp")


def _without_clock(value: Any) -> Any:
    if isinstance(value, dict):
        return {k: _without_clock(v) for k, v in value.items() if k not in CLOCK_FIELDS}
    if isinstance(value, list):
        return [_without_clock(v) for v in value]
    return value


def replayed_messages(path: Path) -> Dict[str, List[Tuple[int, str]]]:
    """Each compared channel's messages in a log: (its time, its JSON without what the
    clock decides), in time order."""
    channels: Dict[str, List[Tuple[int, str]]] = {name: [] for name in CHANNELS}
    with open(path, "rb") as stream:
        for _, channel, message in make_reader(stream).iter_messages(log_time_order=False):
            if channel.topic in channels:
                record = _without_clock(json.loads(message.data))
                channels[channel.topic].append(
                    (message.publish_time, json.dumps(record, sort_keys=True))
                )
    return {name: sorted(found) for name, found in channels.items()}


def differences(
    a: Dict[str, List[Tuple[int, str]]], b: Dict[str, List[Tuple[int, str]]]
) -> List[str]:
    """The first difference of each channel, in words; empty when the two agree."""
    found = []
    for name in CHANNELS:
        left, right = a.get(name, []), b.get(name, [])
        if len(left) != len(right):
            found.append(f"{name}: {len(left)} messages against {len(right)}")
            continue
        for (t_a, one), (t_b, other) in zip(left, right):
            if (t_a, one) != (t_b, other):
                # Where they part, with some of what comes before: a long message's first
                # 200 characters are often the same in both.
                at = next(
                    (k for k, (x, y) in enumerate(zip(one, other)) if x != y),
                    min(len(one), len(other)),
                )
                start = max(0, at - 120)
                found.append(
                    f"{name}: the message at {t_a} ns differs at character {at}: "
                    f"…{one[start : at + 80]} | …{other[start : at + 80]}"
                )
                break
    return found


def replay(code: Path, log: Path, out: Path, config: Optional[str]) -> None:
    """``onboard replay LOG --out OUT`` with the package of ``code`` (a checkout)."""
    env = dict(os.environ, PYTHONPATH=str(code))
    command = [sys.executable, "-m", "onboard", "replay", str(log), "--out", str(out)]
    if config:
        command += ["--config", config]
    done = subprocess.run(
        command, cwd=str(code), env=env, capture_output=True, text=True, timeout=3600
    )
    if done.returncode != 0:
        raise SystemExit(f"replay_identity: {code}: {done.stderr.strip() or done.stdout}")


def main(argv: Optional[Sequence[str]] = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m tools.replay_identity", description=__doc__)
    parser.add_argument("log", metavar="LOG.mcap")
    parser.add_argument("--base", required=True, metavar="REV", help="the revision to hold to")
    parser.add_argument("--config", metavar="F", help="the replays' configuration")
    args = parser.parse_args(argv)
    log = Path(args.log).resolve()
    config = str(Path(args.config).resolve()) if args.config else None
    with tempfile.TemporaryDirectory(prefix="replay-identity-") as folder:
        base = Path(folder) / "base"
        subprocess.run(
            ["git", "-C", str(ROOT), "worktree", "add", "--detach", str(base), args.base],
            check=True,
            capture_output=True,
        )
        try:
            replay(base, log, Path(folder) / "base.mcap", config)
            replay(ROOT, log, Path(folder) / "this.mcap", config)
            old = replayed_messages(Path(folder) / "base.mcap")
            new = replayed_messages(Path(folder) / "this.mcap")
        finally:
            subprocess.run(
                ["git", "-C", str(ROOT), "worktree", "remove", "--force", str(base)],
                check=False,
                capture_output=True,
            )
    found = differences(old, new)
    counts = ", ".join(f"{name} {len(new[name])}" for name in CHANNELS)
    if found:
        print(f"replay_identity: {args.base} and this checkout differ:")
        for line in found:
            print(f"  {line}")
        return 1
    print(f"replay_identity: {args.base} and this checkout replay {log.name} alike ({counts})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
