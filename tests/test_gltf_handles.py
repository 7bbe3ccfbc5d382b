"""Handles of glTF characters found without configuration: by joint names in several dialects, else by the
skeleton's shape; on the MakeHuman/MPFB2 human (CC0, ../shared/data/characters) with its joints renamed."""

from __future__ import annotations

import json
import struct
from collections.abc import Callable
from pathlib import Path

import pytest
from conftest import ROOT

from kinrig.cli import main
from kinrig.io.gltf import glb_bytes
from kinrig.io.gltf_import import find_gltf_handles, load_gltf, read_skin

HUMAN = ROOT.parent / "shared" / "data" / "characters" / "MPFB2Human" / "human_game_engine.glb"
#: the MPFB2 joint of each role
ROLES = {"head": "head", "left_hand": "hand_l", "right_hand": "hand_r", "left_foot": "foot_l", "right_foot": "foot_r"}
WORDS = {"head": "Head", "hand": "Hand", "foot": "Foot"}


def mixamo(name: str, k: int) -> str:
    part, _, side = name.partition("_")
    if name in ROLES.values():
        return f"mixamorig:{ {'l': 'Left', 'r': 'Right', '': ''}[side] }{WORDS[part]}"
    return f"mixamorig:Bone{k}"


def blender(name: str, k: int) -> str:
    part, _, side = name.partition("_")
    return f"{part}.{side.upper()}" if name in ROLES.values() and side else name if name == "head" else f"b{k}"


def suffixed(name: str, k: int) -> str:
    part, _, side = name.partition("_")
    if name in ROLES.values():
        return f"{WORDS[part]}_{ {'l': 'Left', 'r': 'Right', '': ''}[side] }".rstrip("_")
    return f"J{k:02d}"


def nameless(name: str, k: int) -> str:
    return f"n{k}"


def renamed(tmp_path: Path, rename: Callable[[str, int], str]) -> tuple[Path, dict[str, str]]:
    """The human with every node renamed; the map new name → MPFB2 name."""
    if not HUMAN.exists():
        pytest.skip(f"{HUMAN} not here (the shared characters)")
    data = HUMAN.read_bytes()
    length = struct.unpack_from("<I", data, 12)[0]
    document = json.loads(data[20 : 20 + length])
    binary = data[20 + length + 8 :]
    back = {}
    for k, node in enumerate(document["nodes"]):
        if "name" in node:
            node["name"] = rename(node["name"], k)
            back[node["name"]] = HUMAN_NAMES[k]
    path = tmp_path / "human.glb"
    path.write_bytes(glb_bytes(document, binary))
    return path, back


def _names() -> list[str]:
    if not HUMAN.exists():
        return []
    data = HUMAN.read_bytes()
    length = struct.unpack_from("<I", data, 12)[0]
    return [node.get("name", "") for node in json.loads(data[20 : 20 + length])["nodes"]]


HUMAN_NAMES = _names()


@pytest.mark.parametrize("rename", [mixamo, blender, suffixed], ids=["mixamorig:LeftHand", "hand.L", "Hand_Left"])
def test_handles_are_found_by_name_in_each_dialect(rename: Callable[[str, int], str], tmp_path: Path) -> None:
    path, back = renamed(tmp_path, rename)
    rig = read_skin(path).rig
    _, found, missing = find_gltf_handles(path, rig)
    assert not missing
    assert {hit.role: back[hit.body] for hit in found} == ROLES
    assert all(hit.rule == "name" for hit in found)


def test_nameless_joints_are_found_by_shape(tmp_path: Path) -> None:
    path, back = renamed(tmp_path, nameless)
    rig = read_skin(path).rig
    _, found, _ = find_gltf_handles(path, rig)
    assert {hit.role: back[hit.body] for hit in found} == {
        "head": "head",
        "left_hand": "hand_l",  # the palm above the fingers' tips
        "right_hand": "hand_r",
        "left_foot": "ball_l",  # the lowest end of each leg
        "right_foot": "ball_r",
    }
    assert all(hit.rule == "shape" for hit in found)


def test_the_loaded_rig_takes_the_handles_and_inspect_shows_why(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    path, back = renamed(tmp_path, mixamo)
    rig = load_gltf(path)
    assert rig.names is not None
    assert [back[rig.names[j]] for j in rig.handles] == list(ROLES.values())
    assert main(["inspect", str(path)]) == 0
    out = capsys.readouterr().out
    assert "left_hand: mixamorig:LeftHand  [name] 'mixamorig:LeftHand' names a hand; side from its name's side" in out


def test_cesium_mans_handles_are_its_limbs_last_joints() -> None:
    path = ROOT.parent / "shared" / "data" / "characters" / "CesiumMan" / "CesiumMan.glb"
    if not path.exists():
        pytest.skip(f"{path} not here (the shared characters)")
    _, found, _ = find_gltf_handles(path, read_skin(path).rig)
    assert {hit.role: hit.body for hit in found} == {
        "head": "Skeleton_neck_joint_2",
        "left_hand": "Skeleton_arm_joint_L__2_",
        "right_hand": "Skeleton_arm_joint_R__3_",
        "left_foot": "leg_joint_L_5",
        "right_foot": "leg_joint_R_5",
    }


def test_cesium_mans_handles_follow_the_captures_hands_feet_and_head() -> None:
    path = ROOT.parent / "shared" / "data" / "characters" / "CesiumMan" / "CesiumMan.glb"
    walk = ROOT.parent / "shared" / "data" / "motion" / "cmu_12_01_walk.bvh"
    if not path.exists() or not walk.exists():
        pytest.skip("the shared character or the CMU walk is not here")
    from kinrig.io.bvh import read_bvh
    from kinrig.retarget.mapping import map_handles

    rig, motion = load_gltf(path), read_bvh(walk)
    mapping = map_handles(rig, motion)
    assert [motion.names[s] for s in mapping.sources] == ["Head", "LeftHand", "RightHand", "LeftFoot", "RightFoot"]
