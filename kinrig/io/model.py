"""Writing a rig's MJCF model to a file (the converter itself is :mod:`kinrig.core.mjcf`)."""

from __future__ import annotations

from pathlib import Path

from kinrig.core.mjcf import build_spec, compile_spec
from kinrig.core.rig import Rig
from kinrig.io.atomic import write_text_atomic


def write_model(rig: Rig, path: str | Path, *, mesh: bool = True) -> str:
    """Check that the model compiles, then write its MJCF to ``path`` atomically; returns the text."""
    spec, xml = build_spec(rig, mesh=mesh)
    compile_spec(spec)  # refuse to write a file MuJoCo cannot load
    write_text_atomic(path, xml)
    return xml
