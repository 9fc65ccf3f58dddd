"""ONNX Runtime's thread settings against the cores a companion computer gives the service:
which ``[detector] intra_op_threads`` and ``spin_wait`` to set.

    python3 tools/dev.py bench threads [--frames 30] [--rounds 2] [--cores 1,2] [--json]

For each core count (``taskset -c 0..C-1``: the cores the service may use) every thread
count from 1 to C, with the pool spinning and sleeping: ``onboard bench --frames N`` in a
process of its own with that ``[detector]``, the same frames each time. The runs go round
``--rounds`` times, each round in the reverse order of the one before (A B … B A: a
machine's drift falls on every setting alike), and each setting's medians are printed:
both experts' FPS and the process's CPU time a frame. Then, per core count, the setting
with the most BEV frames a second, and the one with the least CPU a frame among those
within 5 % of that. Prints figures; asserts nothing.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any, Dict, List, Sequence, Tuple

from onboard.core import paired

#: Within this share of the best FPS, the least CPU a frame is the better setting.
FPS_TOLERANCE = 0.05

Setting = Tuple[int, int, bool]  # cores, intra_op_threads, spin_wait


def settings(cores: Sequence[int]) -> List[Setting]:
    """Every (cores, threads, spin) this benchmark runs: threads 1..cores, spin on and off."""
    return [(c, t, spin) for c in cores for t in range(1, c + 1) for spin in (True, False)]


def run_one(setting: Setting, frames: int, folder: Path) -> Dict[str, Any]:
    """``onboard bench`` under ``taskset`` with the setting's ``[detector]``: its report."""
    cores, threads, spin = setting
    config = folder / f"c{cores}-t{threads}-{'spin' if spin else 'sleep'}.toml"
    config.write_text(
        f"[detector]\nintra_op_threads = {threads}\nspin_wait = {str(spin).lower()}\n",
        encoding="utf-8",
    )
    command = [
        "taskset", "-c", f"0-{cores - 1}", sys.executable, "-m", "onboard", "bench",
        "--frames", str(frames), "--pairs", "1", "--json", "--config", str(config),
    ]  # fmt: skip
    done = subprocess.run(command, capture_output=True, text=True, check=True, timeout=3600)
    report: Dict[str, Any] = json.loads(done.stdout.splitlines()[-1])
    return report


def figures(reports: Sequence[Dict[str, Any]]) -> Dict[str, float]:
    """The medians over a setting's rounds."""
    return {
        f"{expert}_{key}": paired.median([r[expert][key] for r in reports])
        for expert in ("adaptive", "baseline")
        for key in ("fps", "cpu_ms_per_frame")
    }


def best(rows: Dict[Setting, Dict[str, float]], cores: int) -> Tuple[Setting, Setting]:
    """(the fastest setting for ``cores``, the least CPU a frame within FPS_TOLERANCE of it)."""
    mine = {s: f for s, f in rows.items() if s[0] == cores}
    fastest = max(mine, key=lambda s: mine[s]["adaptive_fps"])
    near = [
        s
        for s in mine
        if mine[s]["adaptive_fps"] >= (1 - FPS_TOLERANCE) * mine[fastest]["adaptive_fps"]
    ]
    thrifty = min(near, key=lambda s: mine[s]["adaptive_cpu_ms_per_frame"])
    return fastest, thrifty


def described(setting: Setting) -> str:
    _, threads, spin = setting
    return f"intra_op_threads = {threads}, spin_wait = {str(spin).lower()}"


def main(argv: Sequence[str]) -> int:
    parser = argparse.ArgumentParser(prog="bench threads", description=__doc__.split("\n")[0])
    parser.add_argument("--frames", type=int, default=30)
    parser.add_argument("--rounds", type=int, default=2)
    parser.add_argument(
        "--cores",
        default=",".join(str(c) for c in range(1, (os.cpu_count() or 1) + 1)),
        help="core counts to give the service, comma-separated (default 1..this machine's)",
    )
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)
    available = os.cpu_count() or 1
    cores = sorted({int(c) for c in args.cores.split(",")})
    if not cores or cores[0] < 1 or cores[-1] > available:
        parser.error(f"--cores must be within 1..{available} (this machine's)")
    order = settings(cores)
    runs: Dict[Setting, List[Dict[str, Any]]] = {s: [] for s in order}
    with tempfile.TemporaryDirectory(prefix="bench-threads-") as folder:
        for round_index in range(args.rounds):
            for setting in order if round_index % 2 == 0 else list(reversed(order)):
                runs[setting].append(run_one(setting, args.frames, Path(folder)))
                print(f"bench threads: {setting} round {round_index + 1}", file=sys.stderr)
    rows = {s: figures(r) for s, r in runs.items()}
    if args.json:
        print(
            json.dumps(
                [{"cores": s[0], "threads": s[1], "spin": s[2], **f} for s, f in rows.items()]
            )
        )
        return 0
    print(
        f"bench threads: onboard bench --frames {args.frames} a run, {args.rounds} rounds "
        "(each the reverse of the one before), medians; the process's CPU a frame"
    )
    print(
        f"  {'cores':>5} {'threads':>7} {'pool':>6} {'bev fps':>8} {'bev CPU':>10} "
        f"{'baseline fps':>12} {'baseline CPU':>13}"
    )
    for (c, t, spin), f in rows.items():
        print(
            f"  {c:5d} {t:7d} {'spins' if spin else 'sleeps':>6} {f['adaptive_fps']:8.1f} "
            f"{f['adaptive_cpu_ms_per_frame']:7.1f} ms {f['baseline_fps']:12.2f} "
            f"{f['baseline_cpu_ms_per_frame']:10.1f} ms"
        )
    for c in cores:
        fastest, thrifty = best(rows, c)
        print(
            f"  {c} core{'s' if c > 1 else ''}: fastest {described(fastest)}; least CPU within "
            f"{100 * FPS_TOLERANCE:.0f} % of it {described(thrifty)}"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
