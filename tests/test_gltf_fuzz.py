"""Mutations of a valid skinned glTF (.glb, .gltf with the buffer embedded, .gltf with a .bin beside it): every
mutant converts and imports its clip, or the command says one line naming the file and exits 2, writing nothing.

The JSON is mutated anywhere (a value replaced by garbage, a key or an item dropped), the binary buffer
overwritten (NaN, random bytes) or cut, the GLB container cut or its header changed.
"""

from __future__ import annotations

import base64
import contextlib
import io
import json
import struct
import tempfile
from pathlib import Path
from typing import Any

import numpy as np
from conftest import synthetic_rig
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from kinrig.cli import main
from kinrig.io.gltf import glb_bytes, gltf_document

GARBAGE: list[Any] = [
    None,
    -1,
    0,
    1,
    2,
    7,
    2**31,
    2**40,
    1e308,
    -0.5,
    3.5,
    float("nan"),
    "",
    "x",
    "data:,",
    "data:application/octet-stream;base64,AAAA",
    "../outside.bin",
    "/etc/hostname",
    [],
    {},
    [0] * 16,
    [1, 2, 3],
    True,
    "VEC4",
    5126,
    5121,
    "CUBICSPLINE",
    "STEP",
]
NAN32 = struct.pack("<f", float("nan"))


def template() -> tuple[dict[str, Any], bytes]:
    """A small skinned character with an animation: the synthetic rig (8 joints, every rotate order)."""
    rig = synthetic_rig()
    rig.names = [f"j{i}" for i in range(rig.num_joints)]
    rng = np.random.default_rng(1)
    times = np.arange(5) / 10.0
    euler = np.radians(rig.rest_euler_deg) + rng.uniform(-0.5, 0.5, (5, rig.num_joints, 3))
    return gltf_document(rig, times=times, euler=euler)


TEMPLATE = template()


def mutate_json(value: Any, data: st.DataObject, depth: int = 0) -> Any:
    """``value`` with one place inside it replaced, dropped or cut."""
    children = (
        list(value.keys()) if isinstance(value, dict) else list(range(len(value))) if isinstance(value, list) else []
    )
    if not children or (depth > 0 and data.draw(st.integers(0, 3)) == 0):
        return data.draw(st.sampled_from(GARBAGE))
    key = data.draw(st.sampled_from(children))
    action = data.draw(st.sampled_from(["into", "into", "into", "drop"]))
    if action == "drop":
        if isinstance(value, dict):
            del value[key]
        else:
            del value[key:]
        return value
    value[key] = mutate_json(value[key], data, depth + 1)
    return value


def mutate_binary(binary: bytes, data: st.DataObject) -> bytes:
    kind = data.draw(st.sampled_from(["nan", "bytes", "cut"]))
    at = data.draw(st.integers(0, max(len(binary) - 4, 0)))
    if kind == "cut":
        return binary[:at]
    patch = NAN32 * data.draw(st.integers(1, 8)) if kind == "nan" else data.draw(st.binary(min_size=1, max_size=16))
    return binary[:at] + patch + binary[at + len(patch) :]


def write(folder: Path, form: str, document: dict[str, Any], binary: bytes) -> Path:
    if form == "glb":
        path = folder / "c.glb"
        path.write_bytes(glb_bytes(document, binary))
        return path
    document = dict(document)
    buffers = document.get("buffers")
    if isinstance(buffers, list) and buffers and isinstance(buffers[0], dict) and "uri" not in buffers[0]:
        buffers = [dict(buffers[0]), *buffers[1:]]
        if form == "gltf":
            buffers[0]["uri"] = "data:application/octet-stream;base64," + base64.b64encode(binary).decode()
        else:
            buffers[0]["uri"] = "c.bin"
        document["buffers"] = buffers
    (folder / "c.bin").write_bytes(binary)
    path = folder / "c.gltf"
    path.write_text(json.dumps(document))
    return path


def run(argv: list[str]) -> tuple[int, str]:
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        code = main(argv)
    return code, err.getvalue()


@settings(max_examples=400, deadline=5000, suppress_health_check=[HealthCheck.too_slow])
@given(data=st.data())
def test_a_mutated_gltf_converts_or_is_refused_in_one_line(data: st.DataObject) -> None:
    document, binary = json.loads(json.dumps(TEMPLATE[0])), TEMPLATE[1]
    form = data.draw(st.sampled_from(["glb", "gltf", "split"]))
    where = data.draw(st.sampled_from(["json", "json", "binary", "container"]))
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp) / "in"
        folder.mkdir()
        (Path(tmp) / "outside.bin").write_bytes(binary)
        if where == "json":
            document = mutate_json(document, data)
            if not isinstance(document, dict):
                document = {"asset": document}
        elif where == "binary":
            binary = mutate_binary(binary, data)
        path = write(folder, form, document, binary)
        if where == "container":
            raw = path.read_bytes()
            at = data.draw(st.integers(0, len(raw) - 1))
            if data.draw(st.booleans()):
                raw = raw[:at]
            else:
                raw = raw[:at] + bytes([raw[at] ^ 0xFF]) + raw[at + 1 :]
            path.write_bytes(raw)
        for command, output in (("convert", "m.xml"), ("import-clip", "c.csv")):
            out = Path(tmp) / output
            code, err = run([command, str(path), "-o", str(out)])
            if code == 0:
                assert out.exists() and err.count("\n") <= 1
                event(f"{command}: written")
            else:
                assert code == 2, err
                lines = err.splitlines()
                assert len(lines) == 1 and lines[0].startswith(f"kinrig: error: {path}: "), err
                assert not out.exists()
                event(f"{command}: refused")
