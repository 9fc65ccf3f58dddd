"""The Jetson's resolution check: what it asks pip for (the resolution itself is a step
of `python3 tools/dev.py check`, against the registry)."""

from __future__ import annotations

from tools.jetson_wheels import platform_tags, runtime_requirements


def test_the_jetson_gets_the_python_3_8_pins() -> None:
    wanted = {r.split("<")[0].split(">")[0].split("=")[0]: r for r in runtime_requirements()}
    assert wanted["numpy"] == "numpy<1.25,>=1.24.4"
    assert wanted["scipy"] == "scipy<1.11,>=1.10.1"
    assert wanted["eclipse-zenoh"] == "eclipse-zenoh==1.5.1"
    assert "tomli" in wanted  # Python 3.8 has no tomllib
    assert all(";" not in r for r in wanted.values())


def test_every_manylinux_tag_up_to_the_jetsons_glibc() -> None:
    tags = platform_tags(31)
    assert tags[0] == "manylinux_2_31_aarch64"
    assert "manylinux_2_28_aarch64" in tags  # eclipse-zenoh 1.5.1, mavsdk 4.1
    assert tags[-2:] == ["manylinux2014_aarch64", "linux_aarch64"]
    assert "manylinux_2_32_aarch64" not in tags
