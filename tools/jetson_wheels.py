"""Do the service's dependencies resolve, as wheels only, for a Jetson on JetPack 5?

    python3 tools/dev.py tool jetson_wheels [--glibc 2.31] [--keep DIR] [--json]

JetPack 5.1 is Ubuntu 20.04 on aarch64 with Python 3.8 (glibc 2.31). The
runtime dependencies of pyproject.toml (their markers evaluated for that
interpreter) are resolved by pip from the package registry with
``--only-binary=:all:`` for cp38 and every manylinux tag up to that glibc
(``manylinux_2_31_aarch64`` down to ``manylinux2014_aarch64``): a dependency, or
one of theirs, without such a wheel fails the check, since the Jetson would
have to compile it. Prints each wheel it resolved. Exit 0 when all resolve,
1 when one does not (pip's reason in one line), 2 on bad arguments.
"""

from __future__ import annotations

import argparse
import json
import re
import subprocess
import sys
import tempfile
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import List, Optional, Sequence

from packaging.requirements import Requirement

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - 3.8-3.10
    import tomli as tomllib

ROOT = Path(__file__).resolve().parent.parent

#: The Jetson's interpreter and machine (JetPack 5.1: Ubuntu 20.04, Python 3.8).
JETSON_ENVIRONMENT = {
    "python_version": "3.8",
    "python_full_version": "3.8.10",
    "platform_machine": "aarch64",
    "sys_platform": "linux",
    "platform_system": "Linux",
    "os_name": "posix",
    "implementation_name": "cpython",
    "platform_python_implementation": "CPython",
}


def runtime_requirements(pyproject: Path = ROOT / "pyproject.toml") -> List[str]:
    """The project's runtime dependencies that apply on the Jetson, markers dropped."""
    declared = tomllib.loads(pyproject.read_text(encoding="utf-8"))["project"]["dependencies"]
    wanted = []
    for text in declared:
        requirement = Requirement(text)
        if requirement.marker is None or requirement.marker.evaluate(JETSON_ENVIRONMENT):
            requirement.marker = None
            wanted.append(str(requirement))
    return wanted


def platform_tags(glibc_minor: int) -> List[str]:
    """Every manylinux tag a glibc 2.``glibc_minor`` aarch64 machine installs."""
    tags = [f"manylinux_2_{minor}_aarch64" for minor in range(glibc_minor, 16, -1)]
    return [*tags, "manylinux2014_aarch64", "linux_aarch64"]


@dataclass(frozen=True)
class Resolution:
    ok: bool
    wheels: List[str]
    not_wheels: List[str]
    error: str


def resolve(requirements: Sequence[str], dest: Path, glibc_minor: int) -> Resolution:
    """pip's resolution into ``dest``: the wheels, or pip's last error line."""
    argv = [sys.executable, "-m", "pip", "download", "--quiet", "--only-binary=:all:"]
    for tag in platform_tags(glibc_minor):
        argv += ["--platform", tag]
    argv += ["--python-version", "3.8", "--implementation", "cp"]
    argv += ["--abi", "cp38", "--abi", "abi3", "--abi", "none", "--dest", str(dest)]
    done = subprocess.run(
        [*argv, *requirements], capture_output=True, text=True, check=False, timeout=1200
    )
    wheels = sorted(p.name for p in dest.glob("*.whl"))
    others = sorted(p.name for p in dest.iterdir() if p.suffix != ".whl")
    errors = [line.strip() for line in done.stderr.splitlines() if line.startswith("ERROR")]
    return Resolution(
        ok=done.returncode == 0 and not others,
        wheels=wheels,
        not_wheels=others,
        error=errors[-1] if errors else done.stderr.strip()[-300:],
    )


def main(argv: Optional[Sequence[str]] = None) -> int:
    parser = argparse.ArgumentParser(prog="jetson_wheels", description=__doc__.split("\n")[0])
    parser.add_argument(
        "--glibc", default="2.31", help="the Jetson's glibc (default 2.31: JetPack 5)"
    )
    parser.add_argument("--keep", type=Path, help="keep the wheels in this folder")
    parser.add_argument("--json", action="store_true", help="the result as JSON")
    args = parser.parse_args(argv)
    match = re.fullmatch(r"2\.(\d+)", args.glibc)
    if match is None or not 17 <= int(match.group(1)) <= 99:
        parser.exit(2, f"jetson_wheels: --glibc {args.glibc!r}: give 2.17 to 2.99\n")
    requirements = runtime_requirements()
    with tempfile.TemporaryDirectory(prefix="jetson-wheels-") as scratch:
        dest = args.keep or Path(scratch)
        dest.mkdir(parents=True, exist_ok=True)
        result = resolve(requirements, dest, int(match.group(1)))
    if args.json:
        print(json.dumps({**asdict(result), "requirements": requirements}, indent=2))
    else:
        print(
            f"jetson_wheels: {len(requirements)} runtime dependencies for cp38 on aarch64, "
            f"glibc {args.glibc} (manylinux_2_{match.group(1)} and older), wheels only"
        )
        for wheel in result.wheels:
            print(f"  {wheel}")
        for other in result.not_wheels:
            print(f"  {other}: not a wheel (the Jetson would build it)")
    if not result.ok:
        print(f"jetson_wheels: does not resolve: {result.error}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
