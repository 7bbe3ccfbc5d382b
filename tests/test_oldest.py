"""The oldest end of the supported range: ``.ci/oldest.txt`` pins exactly the floors pyproject.toml gives (its
dependencies and the test and tools extras, which .ci/run installs), so that the second venv CI tests is the
oldest one pyproject admits and the two lists cannot drift apart."""

from __future__ import annotations

import re
import sys

from conftest import ROOT

if sys.version_info >= (3, 11):
    import tomllib
else:
    import tomli as tomllib

EXTRAS = ("test", "tools")  # the extras .ci/run installs (bench is not tested)
NAME = r"[A-Za-z0-9][A-Za-z0-9._-]*"
VERSION = r"[0-9][0-9.]*"


def normalized(name: str) -> str:
    return re.sub(r"[-_.]+", "-", name).lower()


def pyproject_floors() -> dict[str, str]:
    """{package: floor} of every ``name>=floor`` requirement (markers kept apart: they do not change the floor)."""
    project = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))["project"]
    requirements = list(project["dependencies"])
    for extra in EXTRAS:
        requirements += project["optional-dependencies"][extra]
    floors: dict[str, str] = {}
    for requirement in requirements:
        match = re.fullmatch(rf"\s*({NAME})\s*>=\s*({VERSION})\s*(;.*)?", requirement)
        if match is None:
            assert "==" in requirement, f"pyproject.toml: {requirement!r} has neither a floor nor a pin"
            continue
        name = normalized(match[1])
        assert floors.setdefault(name, match[2]) == match[2], f"pyproject.toml: two floors for {name}"
    return floors


def oldest_pins() -> dict[str, str]:
    """{package: version} of the ``name==version`` lines of .ci/oldest.txt."""
    pins: dict[str, str] = {}
    for line in (ROOT / ".ci" / "oldest.txt").read_text(encoding="utf-8").splitlines():
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        match = re.fullmatch(rf"({NAME})==({VERSION})\s*(;.*)?", line)
        assert match is not None, f".ci/oldest.txt: {line!r} is not name==version"
        pins[normalized(match[1])] = match[2]
    return pins


def test_the_oldest_pins_are_pyprojects_floors() -> None:
    floors, pins = pyproject_floors(), oldest_pins()
    assert floors["mujoco"] == pins["mujoco"]
    assert pins == floors
