"""Automatic weights: cotangent Laplacian, bone ownership, bone heat on synthetic meshes and the course's
characters, and the ``kinrig weights`` command."""

from __future__ import annotations

import shutil
import warnings
from pathlib import Path

import numpy as np
import pytest
from conftest import course_config

from kinrig.cli import main
from kinrig.core.errors import BundleWarning
from kinrig.core.rig import Rig, SkinWeights
from kinrig.io.bundle import load_bundle, read_weights
from kinrig.skinning.weights import Bones, bone_heat_weights, cotangent_laplacian
from kinrig.skinning.weights.visibility import mesh_raycaster

# ---------------------------------------------------------------------------------------------- meshes


def grid(count: int = 7, jitter: float = 0.2, seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(vertices, faces, interior mask) of a triangulated unit square in the z = 0 plane, interior jittered."""
    rng = np.random.default_rng(seed)
    u, v = np.meshgrid(np.linspace(0, 1, count), np.linspace(0, 1, count), indexing="ij")
    vertices = np.stack([u.ravel(), v.ravel(), np.zeros(u.size)], axis=1)
    interior = (u.ravel() > 0) & (u.ravel() < 1) & (v.ravel() > 0) & (v.ravel() < 1)
    vertices[interior, :2] += rng.uniform(-jitter, jitter, (interior.sum(), 2)) / (count - 1)
    index = np.arange(u.size).reshape(count, count)
    a, b, c, d = index[:-1, :-1].ravel(), index[1:, :-1].ravel(), index[1:, 1:].ravel(), index[:-1, 1:].ravel()
    faces = np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)])
    return vertices, faces, interior


def cylinder(length: float = 2.0, radius: float = 0.25, rings: int = 41, sides: int = 16) -> tuple:
    """A closed tube along +x from 0 to ``length`` (two cap centres), as (vertices, faces)."""
    angles = np.linspace(0, 2 * np.pi, sides, endpoint=False)
    xs = np.linspace(0, length, rings)
    ring = np.stack([np.zeros(sides), radius * np.cos(angles), radius * np.sin(angles)], axis=1)
    vertices = np.vstack([ring + [x, 0, 0] for x in xs] + [[[0, 0, 0]], [[length, 0, 0]]])
    faces = []
    for r in range(rings - 1):
        for s in range(sides):
            a, b = r * sides + s, r * sides + (s + 1) % sides
            faces += [[a, b + sides, b], [a, a + sides, b + sides]]
    first, last = rings * sides, rings * sides + 1
    for s in range(sides):
        faces += [[first, s, (s + 1) % sides], [last, (rings - 1) * sides + (s + 1) % sides, (rings - 1) * sides + s]]
    return vertices, np.array(faces, dtype=np.int64)


def chain_rig(vertices: np.ndarray, faces: np.ndarray, joints_x: tuple[float, ...] = (0.0, 1.0, 2.0)) -> Rig:
    """A straight chain 0 → 1 → … along x (no rotations) skinning the given mesh, no weights."""
    count = len(joints_x)
    parents = np.arange(-1, count - 1)
    translations = np.zeros((count, 3))
    translations[:, 0] = np.diff(np.concatenate([[0.0], joints_x]))
    zeros = np.zeros((count, 3))
    return Rig(parents, translations, zeros, zeros.copy(), ["xyz"] * count, vertices, faces, None, [])


def check_rows(weights: SkinWeights, max_influences: int) -> None:
    """Every vertex has 1..max_influences weights in (0, 1], summing to 1."""
    counts = np.bincount(weights.vertex, minlength=weights.num_vertices)
    assert counts.min() >= 1 and counts.max() <= max_influences
    assert np.all(np.isfinite(weights.weight)) and weights.weight.min() > 0 and weights.weight.max() <= 1
    sums = np.bincount(weights.vertex, weights=weights.weight, minlength=weights.num_vertices)
    np.testing.assert_allclose(sums, 1.0, atol=1e-12)


# ------------------------------------------------------------------------------------- cotangent Laplacian


def test_laplacian_reproduces_linear_functions_and_their_energy() -> None:
    vertices, faces, interior = grid()
    laplacian, mass = cotangent_laplacian(vertices, faces)
    assert abs(laplacian - laplacian.T).max() < 1e-14
    np.testing.assert_allclose(np.asarray(laplacian.sum(axis=1)).ravel(), 0.0, atol=1e-12)
    assert mass.sum() == pytest.approx(1.0)  # the unit square's area
    f = 0.7 * vertices[:, 0] - 1.3 * vertices[:, 1]
    # linear elements are exact for linear functions: zero Laplacian inside, energy ∫|∇f|² = |∇f|² · area
    np.testing.assert_allclose((laplacian @ f)[interior], 0.0, atol=1e-12)
    assert f @ laplacian @ f == pytest.approx(0.7**2 + 1.3**2)


def test_laplacian_survives_degenerate_and_nonmanifold_triangles() -> None:
    vertices, faces, _ = grid(5)
    count = vertices.shape[0]
    extra = np.array([vertices[0], (vertices[0] + vertices[1]) / 2, vertices[6] + [1e-9, 0, 0], [3.0, 3.0, 1.0]])
    vertices = np.vstack([vertices, extra])
    bad = np.array(
        [
            [0, 1, count + 1],  # collinear: zero area
            [0, count, 1],  # a vertex at the same place as vertex 0: zero area
            [6, 6, 7],  # a repeated index
            [6, count + 2, 12],  # a needle: vertex 6 and its twin 1e-9 apart
            [0, 1, 5],  # a third triangle on edge (0, 1): non-manifold fin
            list(faces[0]),  # a duplicate face
        ]
    )
    laplacian, mass = cotangent_laplacian(vertices, np.vstack([faces, bad]))  # vertex count + 3 is isolated
    dense = laplacian.toarray()
    assert np.all(np.isfinite(dense)) and np.all(np.isfinite(mass))
    assert np.abs(dense - dense.T).max() < 1e-12
    assert np.linalg.eigvalsh(dense).min() > -1e-9  # still positive semi-definite
    assert mass[count + 3] == 0.0 and not dense[count + 3].any()


# ------------------------------------------------------------------------------------------------ bones


def test_bones_are_owned_by_the_parent_and_leaves_own_none(course_rigs: dict[str, Rig]) -> None:
    rig = course_rigs["armadillo"]
    bones = Bones.of_rig(rig)
    positions = rig.rest_joint_positions()
    assert bones.count == rig.num_joints - 1
    for b in range(bones.count):
        owner = int(bones.owner[b])
        child = [c for c in rig.children(owner) if np.array_equal(positions[c], bones.end[b])]
        assert np.array_equal(bones.start[b], positions[owner]) and child
    leaves = [j for j in range(rig.num_joints) if not rig.children(j)]
    assert leaves and not set(leaves) & set(bones.owner.tolist())
    assert np.count_nonzero(bones.owner == rig.root) == len(rig.children(rig.root))


def test_segment_distance_matches_dense_sampling() -> None:
    rng = np.random.default_rng(1)
    bones = Bones(rng.normal(size=(5, 3)), rng.normal(size=(5, 3)), np.arange(5))
    points = rng.normal(size=(50, 3)) * 2
    t = np.linspace(0, 1, 20001)
    for b in range(bones.count):
        samples = bones.start[b] + t[:, None] * (bones.end[b] - bones.start[b])
        sampled = np.linalg.norm(points[:, None] - samples[None], axis=2).min(axis=1)
        assert np.all(bones.distances(points)[:, b] <= sampled + 1e-12)
        np.testing.assert_allclose(bones.distances(points)[:, b], sampled, atol=1e-3)


# ------------------------------------------------------------------------------------------- visibility


def test_raycaster_blocks_segments_that_cross_the_surface() -> None:
    vertices, faces = cylinder()
    blocked = mesh_raycaster(vertices, faces)
    assert blocked is not None
    on_top = vertices[20 * 16]  # ring 20, angle 0: (1, 0.25, 0)
    starts = np.tile(on_top, (4, 1))
    ends = np.array([[1.0, 0.0, 0.0], [1.0, -1.0, 0.0], [1.0, 1.0, 0.0], on_top])
    # to the axis: inside; through the far wall: blocked; straight out: nothing in the way; zero length: seen
    assert blocked(starts, ends).tolist() == [False, True, False, False]


def test_raycaster_declines_meshes_mujoco_cannot_compile() -> None:
    vertices, faces, _ = grid()  # flat: MuJoCo refuses a mesh of zero volume
    assert mesh_raycaster(vertices, faces) is None
    assert mesh_raycaster(vertices[:3], np.array([[0, 1, 2]])) is None


def two_tubes() -> tuple[Rig, np.ndarray, np.ndarray]:
    """A thick tube on bone 0 → 1 and, 0.3 beside it, a thin one on bone 2 → 3: the thick tube's side facing
    the thin one is nearer to the thin tube's bone. Returns (rig, mask of the thick tube's middle, mask of its
    vertices facing the thin tube)."""
    thick, thick_faces = cylinder(radius=1.0, sides=48)
    thin, thin_faces = cylinder(radius=0.2)
    thin = thin + [0.013, 1.5, 0.007]  # off the thick tube's vertex lines: a ray through a vertex can slip by
    vertices = np.vstack([thick, thin])
    faces = np.vstack([thick_faces, thin_faces + thick.shape[0]])
    parents = np.array([-1, 0, 0, 2])
    translations = np.array([[0, 0, 0], [2, 0, 0], [0.013, 1.5, 0.007], [2, 0, 0]], dtype=float)
    zeros = np.zeros((4, 3))
    rig = Rig(parents, translations, zeros, zeros.copy(), ["xyz"] * 4, vertices, faces, None, [])
    middle = np.zeros(vertices.shape[0], dtype=bool)
    middle[: thick.shape[0]] = (thick[:, 0] > 0.5) & (thick[:, 0] < 1.5)
    return rig, middle, middle & (vertices[:, 1] > 0.9)


def test_visibility_keeps_a_limb_from_claiming_the_body_beside_it() -> None:
    rig, middle, facing = two_tubes()
    seen = bone_heat_weights(rig).dominant_joint()
    assert np.all(seen[middle] == 0)  # the thick tube follows its own bone
    blind = bone_heat_weights(rig, visibility=False).dominant_joint()
    assert np.mean(blind[facing] == 2) > 0.5  # without the test the thin tube's joint takes the facing side
    thin_middle = (np.arange(rig.vertices.shape[0]) >= 48 * 41 + 2) & (np.abs(rig.vertices[:, 0] - 1) < 0.5)
    assert np.all(seen[thin_middle] == 2) and np.all(blind[thin_middle] == 2)


# ------------------------------------------------------------------------------------ bone heat: synthetic


def test_two_bone_tube_is_split_at_the_joint_and_blends_smoothly() -> None:
    rig = chain_rig(*cylinder())
    weights = bone_heat_weights(rig)
    check_rows(weights, 4)
    dense, x = weights.dense(), rig.vertices[:, 0]
    assert not dense[:, 2].any()  # the leaf drives no bone
    np.testing.assert_allclose(dense[:, 0] + dense[:, 1], 1.0, atol=1e-12)
    assert np.all(weights.dominant_joint()[x < 0.85] == 0) and np.all(weights.dominant_joint()[x > 1.15] == 1)
    # joint 0's share falls monotonically along the tube (ring means), through about ½ at the joint
    xs = np.unique(np.round(x, 9))
    share = np.array([dense[np.isclose(x, v), 0].mean() for v in xs])
    assert np.all(np.diff(share) <= 1e-9)
    assert share[np.argmin(abs(xs - 1.0))] == pytest.approx(0.5, abs=0.05)
    assert 0.05 < share[np.argmin(abs(xs - 0.8))] < 0.95  # a blend, not a rigid cut


def test_weights_do_not_depend_on_scale_or_position() -> None:
    vertices, faces = cylinder()
    rig = chain_rig(vertices, faces)
    moved = chain_rig(vertices * 7.0, faces, (0.0, 7.0, 14.0))
    moved.rest_translations[0] += [3.0, -2.0, 5.0]
    moved.vertices = moved.vertices + [3.0, -2.0, 5.0]
    a, b = bone_heat_weights(rig), bone_heat_weights(moved)
    np.testing.assert_array_equal(a.vertex, b.vertex)
    np.testing.assert_allclose(a.weight, b.weight, atol=1e-9)


def test_broken_meshes_still_get_finite_normalised_weights() -> None:
    vertices, faces = cylinder()
    count = vertices.shape[0]
    island = np.array([[1.5, 1.0, 0.0], [1.6, 1.0, 0.0], [1.5, 1.1, 0.0], [1.5, 1.0, 0.1]])  # a tetrahedron
    loose = np.array([[0.2, -0.6, 0.0]])  # in no face
    twin = vertices[:1] + 1e-12
    # a zero-area sliver through the tube's wall: two corners inside see bone 0 → 1, the outer one does not
    # and is coupled to nothing (the sliver adds no stiffness), so it must keep its nearest bone
    sliver = np.array([[1.03, 0.1, 0.0], [1.03, 0.2, 0.0], [1.03, 0.6, 0.0]])
    vertices = np.vstack([vertices, island, loose, twin, sliver])
    tetra = np.array([[0, 2, 1], [0, 1, 3], [1, 2, 3], [0, 3, 2]]) + count
    bad = np.array(
        [[0, count + 5, 1], [0, 0, 1], [0, 1, 17], list(faces[3]), [0, 1, 2], [count + 6, count + 7, count + 8]]
    )
    rig = chain_rig(vertices, np.vstack([faces, tetra, bad]))
    for k in (1, 2, 4):
        check_rows(bone_heat_weights(rig, max_influences=k), k)
    dense = bone_heat_weights(rig).dense()
    assert dense[count + 4, 0] == pytest.approx(1.0)  # the loose vertex: its nearest bone 0 → 1, joint 0
    assert dense[count : count + 4, 1].mean() > 0.9  # the island sits by bone 1 → 2
    assert dense[count + 8, 1] == pytest.approx(1.0)  # the sliver's outer corner: nearest bone 1 → 2


def test_degenerate_rigs_bind_to_the_nearest_bone() -> None:
    vertices, faces = cylinder()
    single = bone_heat_weights(chain_rig(vertices, faces, (0.0,)))  # no segment: a point bone at the root
    assert np.all(single.joint == 0) and np.all(single.weight == 1.0)
    cloud = chain_rig(vertices, np.zeros((0, 3), dtype=np.int64))  # no faces: nothing to diffuse over
    weights = bone_heat_weights(cloud)
    check_rows(weights, 4)
    x = cloud.vertices[:, 0]
    dominant = weights.dominant_joint()
    assert np.all(dominant[x < 0.99] == 0) and np.all(dominant[x > 1.01] == 1)


def test_max_influences_keeps_the_largest_weights() -> None:
    vertices, faces = cylinder()
    rig = chain_rig(vertices, faces, joints_x=(0.0, 0.5, 1.0, 1.5, 2.0))
    full = bone_heat_weights(rig, max_influences=rig.num_joints).dense()
    for k in (1, 2):
        capped = bone_heat_weights(rig, max_influences=k).dense()
        kept = capped > 0
        assert np.all(kept.sum(axis=1) <= k)
        # every kept joint is among the k largest of the uncapped weights
        threshold = -np.sort(-full, axis=1)[:, k - 1 : k]
        assert np.all(full[kept] >= (np.broadcast_to(threshold, full.shape)[kept] - 1e-12))
    # with one influence each vertex is bound rigidly to a joint of largest weight (ties at the joints)
    single = bone_heat_weights(rig, max_influences=1)
    assert np.all(single.weight == 1.0)
    np.testing.assert_allclose(full[single.vertex, single.joint], full.max(axis=1), atol=1e-12)


@pytest.mark.parametrize("bad", [0, -1, 2.5, True])
def test_bad_max_influences_is_refused(bad: object) -> None:
    rig = chain_rig(*cylinder(rings=3))
    with pytest.raises(ValueError, match="max_influences"):
        bone_heat_weights(rig, max_influences=bad)  # type: ignore[arg-type]


# ----------------------------------------------------------------------------- bone heat: course characters


def test_armadillo_dominant_joints_match_the_shipped_weights(course_rigs: dict[str, Rig]) -> None:
    rig = course_rigs["armadillo"]
    assert rig.weights is not None
    ours = bone_heat_weights(rig)
    check_rows(ours, 4)
    share = float(np.mean(ours.dominant_joint() == rig.weights.dominant_joint()))
    print(f"armadillo: dominant joint matches the shipped weights on {share:.1%} of vertices")
    assert share >= 0.80


def test_hand_dominant_joints_match_the_shipped_weights(course_rigs: dict[str, Rig]) -> None:
    rig = course_rigs["hand"]
    assert rig.weights is not None
    share = float(np.mean(bone_heat_weights(rig).dominant_joint() == rig.weights.dominant_joint()))
    print(f"hand: dominant joint matches the shipped weights on {share:.1%} of vertices")
    assert share >= 0.80


@pytest.fixture(scope="module")
def dragon_weights(course_rigs: dict[str, Rig]) -> SkinWeights:
    return bone_heat_weights(course_rigs["dragon"])


def test_dragon_weights_are_valid(course_rigs: dict[str, Rig], dragon_weights: SkinWeights) -> None:
    rig = course_rigs["dragon"]
    assert (dragon_weights.num_vertices, dragon_weights.num_joints) == (rig.vertices.shape[0], rig.num_joints)
    check_rows(dragon_weights, 4)


def test_dragon_dominant_joint_drives_a_nearby_bone(course_rigs: dict[str, Rig], dragon_weights: SkinWeights) -> None:
    """Each vertex's dominant joint drives one of the three bones nearest to it (a bone from the joint to one of
    its children), "nearest" counting either all bones or only those the vertex can see (the rule the method
    attaches by: the side of the rear body that the tail runs along is nearer to the tail's bones, behind two
    layers of skin, and rightly follows the body), with bones within 5 % of the third-nearest distance tied
    (where four bones are almost equally far, which of them wins is a coin toss)."""
    rig = course_rigs["dragon"]
    bones = Bones.of_rig(rig)
    distances = bones.distances(rig.vertices)
    dominant = dragon_weights.dominant_joint()
    owned = bones.owner[None, :] == dominant[:, None]

    def near(dist: np.ndarray, rows: np.ndarray) -> np.ndarray:
        third = np.sort(dist, axis=1)[:, 2]
        return np.where(owned[rows], dist, np.inf).min(axis=1) <= 1.05 * third

    strict = np.any(bones.owner[np.argsort(distances, axis=1)[:, :3]] == dominant[:, None], axis=1)
    ok = near(distances, np.arange(distances.shape[0]))
    blocked = mesh_raycaster(rig.vertices, rig.faces)
    assert blocked is not None
    for v in np.flatnonzero(~ok):  # a few dozen: cast a ray to every bone
        hidden = blocked(
            np.repeat(rig.vertices[v : v + 1], bones.count, axis=0),
            bones.closest_points(np.repeat(rig.vertices[v : v + 1], bones.count, axis=0), np.arange(bones.count)),
        )
        ok[v] = near(np.where(hidden, np.inf, distances[v])[None], np.array([v]))[0]
    print(
        f"dragon: dominant joint drives one of the 3 Euclidean-nearest bones for {strict.mean():.2%} of vertices, "
        f"one of the 3 nearest (all or visible, 5 % ties) for {ok.mean():.2%}"
    )
    assert strict.mean() >= 0.99
    assert np.all(ok)


# ------------------------------------------------------------------------------------------- the command


def copy_bundle_without_weights(name: str, folder: Path) -> Path:
    """The course bundle's files (all but its weights) copied into ``folder``; returns the copy's config."""
    source = course_config(name).parent
    for path in source.iterdir():
        if path.name != "jointWeights.txt":
            shutil.copy(path, folder / path.name)
    return folder / "skin.config"


def test_command_writes_weights_that_load_back(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], dragon_weights: SkinWeights
) -> None:
    config = copy_bundle_without_weights("dragon", tmp_path)
    assert main(["weights", str(config), "-o", str(tmp_path / "jointWeights.txt")]) == 0
    captured = capsys.readouterr()
    assert "jointWeights.txt" in captured.out and "bone heat" in captured.err  # the progress bar
    with warnings.catch_warnings():
        warnings.simplefilter("error", BundleWarning)  # rows must already sum to 1
        rig = load_bundle(config)
    assert rig.weights == dragon_weights
    assert not [p for p in tmp_path.iterdir() if p.name.endswith(".tmp")]


def test_command_options_reach_the_method(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], course_rigs: dict[str, Rig]
) -> None:
    out = tmp_path / "w.txt"
    argv = ["weights", str(course_config("hand")), "-o", str(out), "--max-influences", "2", "--heat", "5"]
    assert main([*argv, "--no-visibility", "--quiet"]) == 0
    assert capsys.readouterr().err == ""
    rig = course_rigs["hand"]
    written = read_weights(out, rig.vertices.shape[0], rig.num_joints)
    assert written == bone_heat_weights(rig, max_influences=2, heat=5.0, visibility=False)
    assert np.bincount(written.vertex).max() == 2


@pytest.mark.parametrize(
    "case, expected",
    [
        ("missing", "skin.config not found"),
        ("broken_mesh", "dragon.obj:"),
        ("zero_influences", "--max-influences must be at least 1"),
        ("output_is_directory", "is a directory"),
    ],
)
def test_command_bad_input_is_one_line_and_exit_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], case: str, expected: str
) -> None:
    config = tmp_path / "skin.config"
    output = tmp_path / "out.txt"
    extra: list[str] = []
    if case != "missing":
        config = copy_bundle_without_weights("dragon", tmp_path)
    if case == "broken_mesh":
        mesh = tmp_path / "dragon.obj"
        mesh.write_text(mesh.read_text().replace("v ", "v nan-ish ", 1))
    if case == "zero_influences":
        extra = ["--max-influences", "0"]
    if case == "output_is_directory":
        output = tmp_path
    assert main(["weights", str(config), "-o", str(output), "--quiet", *extra]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("kinrig: error: ") and expected in err
    assert not output.is_file()


def test_command_help_explains_the_method(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exit_info:
        main(["weights", "--help"])
    assert exit_info.value.code == 0
    text = " ".join(capsys.readouterr().out.split())
    for phrase in ("Baran", "cotangent Laplacian", "--max-influences", "leaf joints get no weight", "it can see"):
        assert phrase in text
