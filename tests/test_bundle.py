"""Loading, writing and validating rig bundles."""

from __future__ import annotations

import os
import shutil
import stat
import warnings
from pathlib import Path

import numpy as np
import pytest
from conftest import course_config, load_course, synthetic_rig

from kinrig.core.errors import BundleError, BundleWarning
from kinrig.core.rig import JointLimit
from kinrig.io.bundle import load_bundle, write_bundle
from kinrig.io.obj import read_obj

EXPECTED = {  # (vertices, triangles, joints, weight rows, handles), as the course's data README lists them
    "armadillo": (5002, 10000, 22, 5002, [15, 19, 4, 8]),
    "hand": (2673, 2 * 2660, 23, 2673, [6, 10, 14, 22, 18]),
    "dragon": (38615, 77226, 28, None, [3, 7, 9, 11, 12, 23, 27]),
}


@pytest.mark.parametrize("name", EXPECTED)
def test_course_bundles_load(name: str) -> None:
    rig = load_course(name)
    vertices, triangles, joints, rows, handles = EXPECTED[name]
    assert rig.vertices.shape == (vertices, 3) and rig.faces.shape == (triangles, 3)
    assert rig.num_joints == joints and rig.handles == handles
    assert rig.parents[0] == -1 and (rig.parents[1:] >= 0).all()
    if rows is None:
        assert rig.weights is None
    else:
        assert rig.weights is not None
        np.testing.assert_allclose(rig.weights.dense().sum(axis=1), 1.0, atol=1e-9)
        assert np.unique(rig.weights.vertex).size == rows


def test_armadillo_mixed_rotate_orders() -> None:
    assert set(load_course("armadillo").rotate_orders) == {"xyz", "zxy"}


def test_dragon_warns_that_weights_are_absent() -> None:
    with pytest.warns(BundleWarning, match="jointWeights.txt: weights file not found"):
        load_bundle(course_config("dragon"))


@pytest.mark.parametrize("name", ["armadillo", "hand"])
def test_round_trip_gives_equal_data(name: str, tmp_path: Path) -> None:
    rig = load_course(name)
    again = load_bundle(write_bundle(rig, tmp_path / name))
    assert again == rig


def test_round_trip_with_names_and_limits(tmp_path: Path) -> None:
    rig = synthetic_rig()
    rig.names = [f"bone{i}" for i in range(rig.num_joints)]
    rig.limits = {1: {"x": JointLimit(-45.0, 30.5)}, 3: {"y": JointLimit(-10.0, 10.0), "z": JointLimit(0.0, 90.0)}}
    again = load_bundle(write_bundle(rig, tmp_path / "synthetic"))
    assert again == rig
    assert again.joint_name(2) == "bone2"


def test_obj_reader_keeps_vertex_order_and_reads_every_face_form(tmp_path: Path) -> None:
    obj = tmp_path / "m.obj"
    obj.write_text(
        "# comment\nv 0 0 0\nv 1 0 0\nvt 0 0\nv 1 1 0\nvn 0 0 1\nv 0 1 0\ng part\nusemtl x\n"
        "f 1 2 3\nf 1/1 3/1 4/1\nf 1//1 2//1 4//1\nf 1/1/1 2/1/1 3/1/1 4/1/1\nf -4 -3 -2\n"
    )
    vertices, faces = read_obj(obj)
    np.testing.assert_array_equal(vertices[:, 0], [0, 1, 1, 0])
    np.testing.assert_array_equal(faces, [[0, 1, 2], [0, 2, 3], [0, 1, 3], [0, 1, 2], [0, 2, 3], [0, 1, 2]])


def test_hand_quads_are_fan_triangulated() -> None:
    rig = load_course("hand")
    first = course_config("hand").parent / "hand.obj"
    quad = next(line for line in first.read_text().splitlines() if line.startswith("f "))
    a, b, c, d = (int(token.split("/")[0]) - 1 for token in quad.split()[1:])
    np.testing.assert_array_equal(rig.faces[:2], [[a, b, c], [a, c, d]])


# --- validation: every defect is one BundleError naming the file and the line ----------------------------


@pytest.fixture
def bundle(tmp_path: Path) -> Path:
    """A writable copy of the synthetic bundle; returns its folder."""
    write_bundle(synthetic_rig(), tmp_path / "b", mesh_name="mesh.obj")
    return tmp_path / "b"


def replace_line(path: Path, line: int, text: str) -> None:
    lines = path.read_text().splitlines()
    lines[line - 1] = text
    path.write_text("\n".join(lines) + "\n")


def expect_error(folder: Path, file: str, line: int | None, match: str) -> None:
    with pytest.raises(BundleError, match=match) as info:
        load_bundle(folder / "skin.config")
    assert info.value.path.name == file
    assert info.value.line == line
    where = f"{file}:{line}:" if line is not None else f"{file}:"
    assert where in str(info.value) and "\n" not in str(info.value)


def test_missing_mesh_file(bundle: Path) -> None:
    (bundle / "mesh.obj").unlink()
    expect_error(bundle, "mesh.obj", None, "mesh file not found")


@pytest.mark.parametrize("name", ["/", ".", ".."])
def test_a_folder_as_mesh_file_names_the_config_line(bundle: Path, name: str) -> None:
    config = bundle / "skin.config"
    lines = config.read_text().splitlines()
    at = lines.index("*meshFilename") + 1
    lines[at] = name
    config.write_text("\n".join(lines) + "\n")
    expect_error(bundle, "skin.config", at + 1, "a directory, not a file")


def test_missing_config_key(bundle: Path) -> None:
    config = bundle / "skin.config"
    config.write_text(config.read_text().replace("*jointHierarchyFilename\njointHierarchy.txt\n", ""))
    expect_error(bundle, "skin.config", None, r"missing key \*jointHierarchyFilename")


def test_unknown_config_key(bundle: Path) -> None:
    config = bundle / "skin.config"
    config.write_text("*meshFile\nx.obj\n" + config.read_text())
    expect_error(bundle, "skin.config", 1, r"unknown key \*meshFile")


def test_key_without_value(bundle: Path) -> None:
    config = bundle / "skin.config"
    config.write_text(config.read_text().replace("3, 5, 7", ""))
    line = config.read_text().splitlines().index("*IKJointIDs") + 1
    expect_error(bundle, "skin.config", line, r"key \*IKJointIDs has no value")


def test_key_given_twice(bundle: Path) -> None:
    config = bundle / "skin.config"
    config.write_text(config.read_text() + "*IKJointIDs\n1\n")
    line = len(config.read_text().splitlines()) - 1
    expect_error(bundle, "skin.config", line, r"key \*IKJointIDs given twice")


def test_non_numeric_rest_transform(bundle: Path) -> None:
    replace_line(bundle / "jointRestTransforms.txt", 2, "1.0 abc" + " 0" * 22)
    expect_error(bundle, "jointRestTransforms.txt", 2, "'abc' is not a number")


def test_nan_rest_transform(bundle: Path) -> None:
    replace_line(bundle / "jointRestTransforms.txt", 3, "nan" + " 0" * 23)
    expect_error(bundle, "jointRestTransforms.txt", 3, "not finite")


def test_wrong_rest_transform_count(bundle: Path) -> None:
    replace_line(bundle / "jointRestTransforms.txt", 1, "0 0 0")
    expect_error(bundle, "jointRestTransforms.txt", 4, "expected 72 numbers")


def test_unknown_rotate_order(bundle: Path) -> None:
    replace_line(bundle / "jointRestTransforms.txt", 4, "xyz xyz abc xyz xyz xyz xyz xyz")
    expect_error(bundle, "jointRestTransforms.txt", 4, "joint 2: unknown rotate order 'abc'")


def test_parent_out_of_range(bundle: Path) -> None:
    (bundle / "jointHierarchy.txt").write_text("-1 0 1\n2 1 9\n0 6\n")
    expect_error(bundle, "jointHierarchy.txt", 2, "joint 5: parent 9 is out of range")


def test_several_roots(bundle: Path) -> None:
    (bundle / "jointHierarchy.txt").write_text("-1\n0\n1\n2\n-1\n4\n0\n6\n")
    expect_error(bundle, "jointHierarchy.txt", 5, "exactly one root")


def test_cycle(bundle: Path) -> None:
    (bundle / "jointHierarchy.txt").write_text("-1\n0\n3\n2\n1\n4\n0\n6\n")
    expect_error(bundle, "jointHierarchy.txt", 3, "joint 2 is on a cycle")


def test_non_integer_parent(bundle: Path) -> None:
    (bundle / "jointHierarchy.txt").write_text("-1 0 1 2\n1 4.5 0 6\n")
    expect_error(bundle, "jointHierarchy.txt", 2, "'4.5' is not an integer")


def test_empty_hierarchy(bundle: Path) -> None:
    (bundle / "jointHierarchy.txt").write_text("\n")
    expect_error(bundle, "jointHierarchy.txt", None, "empty")


def weight_lines(bundle: Path) -> list[str]:
    return (bundle / "jointWeights.txt").read_text().splitlines()


def test_weight_vertex_out_of_range(bundle: Path) -> None:
    replace_line(bundle / "jointWeights.txt", 5, "48 1 0.25")
    expect_error(bundle, "jointWeights.txt", 5, "vertex 48 is out of range 0..47")


def test_weight_joint_out_of_range(bundle: Path) -> None:
    replace_line(bundle / "jointWeights.txt", 6, "1 8 0.75")
    expect_error(bundle, "jointWeights.txt", 6, "joint 8 is out of range 0..7")


def test_negative_weight(bundle: Path) -> None:
    replace_line(bundle / "jointWeights.txt", 4, "1 0 -0.5")
    expect_error(bundle, "jointWeights.txt", 4, "negative weight")


def test_non_finite_weight(bundle: Path) -> None:
    replace_line(bundle / "jointWeights.txt", 4, "1 0 inf")
    expect_error(bundle, "jointWeights.txt", 4, "not finite")


def test_weight_counts_must_match(bundle: Path) -> None:
    replace_line(bundle / "jointWeights.txt", 1, "47")
    expect_error(bundle, "jointWeights.txt", 1, "vertex count 47 but the mesh has 48")


def test_vertex_without_weight_is_refused(bundle: Path) -> None:
    lines = [line for line in weight_lines(bundle) if not line.startswith("7 ")]
    (bundle / "jointWeights.txt").write_text("\n".join(lines) + "\n")
    expect_error(bundle, "jointWeights.txt", None, "vertex 7 has no weight")


def test_rows_not_summing_to_one_are_renormalised_with_a_warning(bundle: Path) -> None:
    replace_line(bundle / "jointWeights.txt", 3, "0 0 1.5")
    with pytest.warns(BundleWarning, match="1 vertices have weights not summing to 1"):
        rig = load_bundle(bundle / "skin.config")
    assert rig.weights is not None
    np.testing.assert_allclose(rig.weights.dense().sum(axis=1), 1.0, atol=1e-12)


def test_ik_id_out_of_range(bundle: Path) -> None:
    config = bundle / "skin.config"
    config.write_text(config.read_text().replace("3, 5, 7", "3, 5, 8"))
    line = config.read_text().splitlines().index("3, 5, 8") + 1
    expect_error(bundle, "skin.config", line, "IK joint id 8 is out of range 0..7")


def test_face_indexing_a_missing_vertex(bundle: Path) -> None:
    with open(bundle / "mesh.obj", "a") as handle:
        handle.write("f 1 2 49\n")
    line = len((bundle / "mesh.obj").read_text().splitlines())
    expect_error(bundle, "mesh.obj", line, "face refers to vertex 49, the mesh has 48")


def test_empty_mesh(bundle: Path) -> None:
    (bundle / "mesh.obj").write_text("# nothing\n")
    expect_error(bundle, "mesh.obj", None, "no vertices")


def test_joint_info_errors(bundle: Path) -> None:
    config = bundle / "skin.config"
    config.write_text(config.read_text() + "*jointInfoFilename\njointInfo.txt\n")
    (bundle / "jointInfo.txt").write_text("0 root\n1 arm x 10 -10\n")
    expect_error(bundle, "jointInfo.txt", 2, "lower 10.0 is above upper -10.0")
    (bundle / "jointInfo.txt").write_text("0 root\n1 root\n")
    expect_error(bundle, "jointInfo.txt", None, "unique")
    (bundle / "jointInfo.txt").write_text("0 target_3\n")
    expect_error(bundle, "jointInfo.txt", 1, "not a usable joint name")


def test_failed_write_leaves_old_file(tmp_path: Path) -> None:
    rig = synthetic_rig()
    config = write_bundle(rig, tmp_path)
    before = (tmp_path / "mesh.obj").read_bytes()
    rig.vertices = np.array([[0.0, 0.0, object()]], dtype=object)  # cannot be formatted as a float
    with pytest.raises(TypeError):
        write_bundle(rig, tmp_path)
    assert (tmp_path / "mesh.obj").read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir() if p.name.startswith(".")) == []
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert load_bundle(config).vertices.shape == (48, 3)


def test_bundle_folder_may_be_given_instead_of_config(tmp_path: Path) -> None:
    shutil.copytree(course_config("hand").parent, tmp_path / "hand")
    assert load_bundle(tmp_path / "hand").num_joints == 23


def test_written_files_get_ordinary_permissions(tmp_path: Path) -> None:
    config = write_bundle(synthetic_rig(), tmp_path)
    umask = os.umask(0)
    os.umask(umask)
    assert stat.S_IMODE(config.stat().st_mode) == 0o666 & ~umask
