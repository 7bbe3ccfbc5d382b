#!/usr/bin/env python3
"""Generate kinrig's own character, "critter", deterministically: ``data/critter/`` and ``models/critter.xml``.

    python tools/make_character.py [--out DIR] [--spacing METRES]

writes ``DIR/data/critter/{critter.obj, jointHierarchy.txt, jointRestTransforms.txt, jointWeights.txt,
jointInfo.txt, skin.config}`` and ``DIR/models/critter.xml`` (DIR defaults to the repository). Nothing comes
from the course's files: the skeleton is laid out below, the mesh is an implicit surface around it.

Skeleton. Each joint is designed by its rest position p_i in world coordinates (metres, z up, facing −y),
an aim point (its main child) and a "bend" hint. Its rest frame F_i has x along the bone (towards the aim),
y the hint made orthogonal to x (the side a positive z rotation bends the bone towards) and z = x × y.
Each joint also gets a rest Euler angle triple e_i (degrees, its own rotate order); the joint orient is what
is left over,

    R_orient(i) = F_parent(i)ᵀ · F_i · R_euler(e_i)ᵀ,      t_i = F_parent(i)ᵀ (p_i − p_parent(i)),

so forward kinematics at the rest angles reproduces F_i and p_i exactly, the local frames are bone-aligned
and non-trivial (as a rigger's are), and zero angles are a different, valid pose. Orients are stored as
xyz Euler angles. Right-side joints mirror the left: the frame is mirrored through x = 0 and angles and
limits map (x, y, z) → (−x, −y, z), which is the same rotation seen in a mirror.

IK. ``jointInfo.txt`` also gives each trunk joint an IK stiffness (``STIFFNESS``: pelvis, spine and chest much
stiffer than the limbs, so that dragging a hand moves that arm).

Mesh. A smooth union of round cones and ellipsoids around the bones (belly, big head with cheeks, muzzle,
button nose, eyes with button pupils, a carved smile, long cupped ears, mitten hands, big flat-soled feet, a
bushy curled tail), meshed with marching cubes and Taubin-smoothed (see implicit_surface.py). Weights are
kinrig's bone-heat automatic weights. Numbers are rounded (lengths to 1e-6 m, angles to 1e-6°, weights to
1e-7) so that last-bit differences between machines' maths libraries do not change the files.
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
from implicit_surface import Ellipsoid, HalfSpace, RoundCone, Step, mesh, signed_volume, sphere

from kinrig.core.rig import JointLimit, Rig, SkinWeights
from kinrig.core.rotations import euler_angles, euler_matrix
from kinrig.io.bundle import write_bundle
from kinrig.io.model import write_model
from kinrig.skinning.weights import bone_heat_weights

REPO = Path(__file__).resolve().parent.parent
NAME = "critter"
DEFAULT_SPACING = 0.011  # marching-cubes grid step (m): about 15.5k vertices
MAX_INFLUENCES = 4
FRONT, BACK, UP, DOWN = (0, -1, 0), (0, 1, 0), (0, 0, 1), (0, 0, -1)

Vec = tuple[float, float, float]
Range = tuple[float, float]


@dataclass(frozen=True)
class JointSpec:
    """One joint of the design (left side for paired joints): see the module docstring."""

    name: str
    parent: str | None
    position: Vec
    aim: Vec | None  # None for an end joint: it continues its parent's bone
    hint: Vec
    order: str
    rest: Vec  # rest Euler angles (x, y, z), degrees
    limits: tuple[Range, Range, Range] | None  # (x, y, z) ranges in degrees; None = free (the root)
    paired: bool = False  # also make a mirrored _R joint


# Landmarks of the rest pose (left side), shared by the skeleton and the shapes around it: standing, legs apart,
# arms in an A-pose well clear of the belly, facing -y.
PELVIS, SPINE_BASE, CHEST = (0, 0.005, 0.41), (0, 0.01, 0.51), (0, 0.0, 0.62)
NECK, HEAD, HEAD_TOP, NOSE = (0, -0.01, 0.71), (0, -0.02, 0.77), (0, -0.035, 0.985), (0, -0.212, 0.862)
EAR, EAR_AXIS = (0.075, 0.0, 0.95), (0.1, 0.04, 0.21)  # the ear is 1.04 axis lengths long
EAR_TIP = (EAR[0] + 0.75 * EAR_AXIS[0], EAR[1] + 0.75 * EAR_AXIS[1], EAR[2] + 0.75 * EAR_AXIS[2])
CLAVICLE, SHOULDER, ELBOW = (0.025, 0.0, 0.655), (0.115, 0.0, 0.668), (0.232, -0.012, 0.572)
WRIST, KNUCKLES, HAND_TIP = (0.318, -0.045, 0.462), (0.356, -0.06, 0.4), (0.362, -0.062, 0.39)
HIP, KNEE, ANKLE = (0.078, 0.0, 0.385), (0.092, -0.018, 0.215), (0.098, 0.005, 0.075)
TOE, TOE_TIP = (0.104, -0.085, 0.03), (0.107, -0.135, 0.026)
TAIL_POINTS: list[Vec] = [(0, 0.075, 0.385), (0, 0.17, 0.32), (0, 0.27, 0.33), (0, 0.345, 0.41), (0, 0.365, 0.53)]
END = ((-10, 10), (-10, 10), (-10, 10))  # end joints drive no bone: a small range keeps them tidy

# Rotate orders use all six; rest angles are a few degrees, orients take up the rest. Columns: name, parent,
# position, aim, bend hint, rotate order, rest angles (x, y, z) and limits ((x), (y), (z)) in degrees.
# fmt: off
SPINE = [
    JointSpec("pelvis", None, PELVIS, SPINE_BASE, FRONT, "xyz", (4, -3, 6), None),
    JointSpec("spine", "pelvis", SPINE_BASE, CHEST, FRONT, "zxy", (2, 1, 5), ((-25, 25), (-20, 20), (-20, 35))),
    JointSpec("chest", "spine", CHEST, NECK, FRONT, "yzx", (-2, 2, 6), ((-25, 25), (-20, 20), (-20, 30))),
    JointSpec("neck", "chest", NECK, HEAD, FRONT, "xzy", (3, -2, -8), ((-40, 40), (-25, 25), (-30, 40))),
    JointSpec("head", "neck", HEAD, HEAD_TOP, FRONT, "yxz", (-4, 3, 10), ((-50, 50), (-30, 30), (-35, 35))),
    JointSpec("head_top", "head", HEAD_TOP, None, FRONT, "zyx", (0, 0, 0), END),
    JointSpec("nose", "head", NOSE, None, UP, "xzy", (0, 0, 0), END),
    JointSpec("ear", "head", EAR, EAR_TIP, BACK, "zyx", (6, 8, -12), ((-20, 20), (-25, 25), (-40, 30)), True),
    JointSpec("ear_tip", "ear", EAR_TIP, None, BACK, "yxz", (0, 0, 0), END, True),
]
ARM = [
    JointSpec("clavicle", "chest", CLAVICLE, SHOULDER, UP, "xzy", (0, 4, 10), ((-10, 10), (-20, 20), (-15, 30)), True),
    JointSpec("upper_arm", "clavicle", SHOULDER, ELBOW, FRONT, "yzx", (10, 30, 5), ((-80, 80), (-40, 100), (-60, 100)),
              True),
    JointSpec("forearm", "upper_arm", ELBOW, WRIST, FRONT, "zxy", (-10, 2, 20), ((-80, 80), (-10, 10), (0, 150)), True),
    JointSpec("hand", "forearm", WRIST, HAND_TIP, FRONT, "xyz", (5, -6, 10), ((-60, 60), (-30, 30), (-70, 70)), True),
    JointSpec("hand_tip", "hand", HAND_TIP, None, FRONT, "zxy", (0, 0, 0), END, True),
]
LEG = [
    JointSpec("thigh", "pelvis", HIP, KNEE, FRONT, "yxz", (-3, 5, 8), ((-40, 40), (-20, 60), (-40, 110)), True),
    JointSpec("shin", "thigh", KNEE, ANKLE, BACK, "zyx", (2, -1, 12), ((-10, 10), (-5, 5), (0, 140)), True),
    JointSpec("foot", "shin", ANKLE, TOE, DOWN, "xzy", (1, 3, -8), ((-20, 20), (-25, 25), (-40, 50)), True),
    JointSpec("toe", "foot", TOE, TOE_TIP, DOWN, "yzx", (0, -2, 10), ((-5, 5), (-5, 5), (-50, 40)), True),
    JointSpec("toe_tip", "toe", TOE_TIP, None, DOWN, "xyz", (0, 0, 0), END, True),
]
TAIL = [
    JointSpec(f"tail_{k + 1}", "pelvis" if k == 0 else f"tail_{k}", TAIL_POINTS[k], TAIL_POINTS[k + 1], UP, order,
              (0, 4 - 2 * k, 12), ((-20, 20), (-45, 45), (-40, 60)))
    for k, order in enumerate(("zyx", "xyz", "yzx", "zxy"))
] + [JointSpec("tail_tip", "tail_4", TAIL_POINTS[4], None, UP, "yxz", (0, 0, 0), END)]
# Helper end joints inside the torso (belly, breast, back): their bones put the torso's surface near a bone of
# the spine or chest, so that bone heat gives it few, dominant influences; without them the wide torso takes
# small weights from many joints and keeping the 4 largest leaves seams that show when it bends. Listed last so
# that the other joints' indices stay put (hardware/critter.toml names DOFs by index).
HELPERS = [
    JointSpec("belly", "spine", (0, -0.08, 0.50), None, UP, "zyx", (0, 0, 0), END),
    JointSpec("breast", "chest", (0, -0.06, 0.625), None, UP, "xzy", (0, 0, 0), END),
    JointSpec("back", "spine", (0, 0.07, 0.52), None, UP, "yzx", (0, 0, 0), END),
]
# fmt: on
HANDLES = ("hand_L", "hand_R", "foot_L", "foot_R", "head_top")
#: IK stiffness by joint name (both sides for paired joints; others 1): the trunk is stiff so that a dragged limb
#: does the work (the pelvis carries every handle, spine and chest both arms and the head),
#: the neck a little stiff (the head turns first), tail, limbs and ears free.
STIFFNESS = {"pelvis": 1e6, "spine": 1e4, "chest": 1e4, "neck": 10.0}


def expand(specs: list[JointSpec]) -> list[JointSpec]:
    """Paired joints become name_L and a mirrored name_R (parents renamed to the same side)."""
    paired = {s.name for s in specs if s.paired}

    def side(name: str | None, suffix: str) -> str | None:
        return f"{name}_{suffix}" if name in paired else name

    def mirror(v: Vec) -> Vec:
        return (-v[0], v[1], v[2])

    left, right = [], []
    for s in specs:
        if not s.paired:
            left.append(s)
            continue
        left.append(replace(s, name=f"{s.name}_L", parent=side(s.parent, "L")))
        limits = (
            None
            if s.limits is None
            else ((-s.limits[0][1], -s.limits[0][0]), (-s.limits[1][1], -s.limits[1][0]), s.limits[2])
        )
        right.append(
            replace(
                s,
                name=f"{s.name}_R",
                parent=side(s.parent, "R"),
                position=mirror(s.position),
                aim=None if s.aim is None else mirror(s.aim),
                hint=mirror(s.hint),
                rest=(-s.rest[0], -s.rest[1], s.rest[2]),
                limits=limits,
            )
        )
    return left + right


def joint_specs() -> list[JointSpec]:
    """All joints in file order: spine, head and ears, arms (L, R), legs (L, R), tail; end joints aimed."""
    specs = expand(SPINE) + expand(ARM) + expand(LEG) + TAIL + HELPERS
    position = {s.name: s.position for s in specs}
    aimed = []
    for s in specs:
        if s.aim is None:  # continue the parent's bone
            assert s.parent is not None
            p, q = np.asarray(s.position), np.asarray(position[s.parent])
            aim = 2 * p - q
            s = replace(s, aim=(float(aim[0]), float(aim[1]), float(aim[2])))
        aimed.append(s)
    return aimed


def orthonormal_frame(direction: Vec | np.ndarray, hint: Vec) -> np.ndarray:
    """F (3×3, columns x y z): x along ``direction``, y the hint made orthogonal to x, z = x × y."""
    x = np.asarray(direction, dtype=np.float64)
    x = x / np.linalg.norm(x)
    y = np.asarray(hint, dtype=np.float64)
    y = y - (y @ x) * x
    y /= np.linalg.norm(y)
    return np.column_stack([x, y, np.cross(x, y)])


def bone_frame(spec: JointSpec) -> np.ndarray:
    """The joint's rest frame: x towards its aim, y towards its bend hint."""
    assert spec.aim is not None, spec.name
    return orthonormal_frame(np.subtract(spec.aim, spec.position), spec.hint)


def build_skeleton(specs: list[JointSpec]) -> Rig:
    """The rig (no mesh yet): parents, translations, rest angles and orients as in the module docstring."""
    index = {s.name: i for i, s in enumerate(specs)}
    frames = [bone_frame(s) for s in specs]
    parents = np.array([-1 if s.parent is None else index[s.parent] for s in specs], dtype=np.int64)
    translations, orients = np.zeros((len(specs), 3)), np.zeros((len(specs), 3))
    rest = np.array([s.rest for s in specs], dtype=np.float64)
    for i, s in enumerate(specs):
        parent_frame = np.eye(3) if parents[i] < 0 else frames[parents[i]]
        parent_position = np.zeros(3) if parents[i] < 0 else np.asarray(specs[parents[i]].position)
        orient = parent_frame.T @ frames[i] @ euler_matrix(np.radians(rest[i]), s.order).T
        orients[i] = np.degrees(euler_angles(orient, "xyz"))  # R = Rz·Ry·Rx, |θy| ≤ 90°
        translations[i] = parent_frame.T @ (np.asarray(s.position) - parent_position)
    limits: dict[int, dict[str, JointLimit]] = {}
    for i, s in enumerate(specs):
        if s.limits is None:
            continue
        limits[i] = {axis: JointLimit(float(lo), float(hi)) for axis, (lo, hi) in zip("xyz", s.limits, strict=True)}
        for axis, value in zip("xyz", rest[i], strict=True):
            assert limits[i][axis].lower < value < limits[i][axis].upper, (s.name, axis)
    return Rig(
        parents=parents,
        rest_translations=np.round(translations, 6) + 0.0,  # + 0.0 turns -0.0 into 0.0
        rest_euler_deg=rest + 0.0,
        joint_orients_deg=np.round(orients, 6) + 0.0,
        rotate_orders=[s.order for s in specs],
        vertices=np.zeros((0, 3)),
        faces=np.zeros((0, 3), dtype=np.int64),
        weights=None,
        handles=[index[h] for h in HANDLES],
        names=[s.name for s in specs],
        limits=limits,
        stiffness={
            i: STIFFNESS[n.removesuffix("_L").removesuffix("_R")]
            for n, i in index.items()
            if n.removesuffix("_L").removesuffix("_R") in STIFFNESS
        },
    )


def frame_towards(direction: Vec, hint: Vec) -> tuple[Vec, Vec, Vec]:
    """Axes (x, y, z) of :func:`orthonormal_frame` as tuples, for an :class:`Ellipsoid`."""
    x, y, z = (tuple(float(c) for c in column) for column in orthonormal_frame(direction, hint).T)
    return x, y, z  # type: ignore[return-value]


def side_shapes(s: float) -> list[Step]:
    """Ear, arm, hand, leg and foot of one side (s = +1 left, −1 right), in world coordinates."""

    def m(p: Vec | np.ndarray) -> Vec:
        return (s * float(p[0]), float(p[1]), float(p[2]))

    def v(p: Vec) -> np.ndarray:
        return np.array(m(p))

    def t(p: np.ndarray) -> Vec:
        return (float(p[0]), float(p[1]), float(p[2]))

    # ear: a long leaf along the ear bone, thin front to back, its front face cupped by a carved hollow
    ear_axis = v(EAR_AXIS)
    ear_frame = frame_towards(t(ear_axis), FRONT)
    ear_centre = v(EAR) + 0.13 * ear_axis / np.linalg.norm(ear_axis) + 0.004 * np.array(ear_frame[1])
    hollow = ear_centre + 0.026 * np.array(ear_frame[1]) + 0.012 * np.array(ear_frame[0])
    steps = [
        Step(Ellipsoid(t(ear_centre), (0.115, 0.026, 0.056), ear_frame), 0.025),
        Step(Ellipsoid(t(hollow), (0.088, 0.016, 0.038), ear_frame), 0.008, carve=True),
        # arm: round shoulder, upper arm and forearm tapering to the wrist
        Step(sphere(m(SHOULDER), 0.05), 0.04),
        Step(RoundCone(m(SHOULDER), m(ELBOW), 0.045, 0.035), 0.025),
        Step(RoundCone(m(ELBOW), m(WRIST), 0.035, 0.03), 0.02),
    ]
    # hand: a mitten palm along the hand bone, three fat fingers fanned out and a thumb to the front
    wrist, knuckles = v(WRIST), v(KNUCKLES)
    along = knuckles - wrist
    palm_frame = frame_towards(t(along), FRONT)
    steps.append(Step(Ellipsoid(t(wrist + 0.55 * along), (0.05, 0.042, 0.029), palm_frame), 0.02))
    width = np.array(palm_frame[1])  # across the palm, towards the front
    for spread in (-1.0, 0.0, 1.0):
        root = knuckles + 0.02 * spread * width
        tip = root + 0.036 * along / np.linalg.norm(along) + 0.012 * spread * width
        steps.append(Step(RoundCone(t(root), t(tip), 0.018, 0.016), 0.012))
    thumb = wrist + 0.5 * along - 0.03 * width
    steps.append(Step(RoundCone(t(thumb), t(thumb - 0.032 * width + 0.01 * along), 0.018, 0.016), 0.012))
    steps += [
        # leg: chubby thigh, shin, a big foot with three toes
        Step(RoundCone(m(HIP), m(KNEE), 0.07, 0.048), 0.05),
        Step(RoundCone(m(KNEE), m(ANKLE), 0.048, 0.038), 0.03),
        Step(
            Ellipsoid(m((0.101, -0.035, 0.036)), (0.088, 0.055, 0.042), frame_towards(m((0.03, -0.99, -0.1)), UP)), 0.03
        ),
    ]
    for spread in (-1.0, 0.0, 1.0):
        base = m((TOE[0] + 0.027 * spread, TOE[1] - 0.005, TOE[2] + 0.002))
        tip = m((TOE_TIP[0] + 0.035 * spread, TOE_TIP[1] - 0.007 + 0.01 * abs(spread), TOE_TIP[2]))
        steps.append(Step(RoundCone(base, tip, 0.027, 0.023), 0.02))
    return steps


def shape_steps() -> list[Step]:
    """The whole body as blend steps, biggest first (later steps blend into what is there)."""
    steps = [
        # torso: hips, round belly, chest, neck
        Step(Ellipsoid((0, 0.012, 0.41), (0.125, 0.105, 0.085)), 0.05),
        Step(Ellipsoid((0, -0.018, 0.505), (0.14, 0.13, 0.155)), 0.06),
        Step(Ellipsoid((0, 0.0, 0.63), (0.12, 0.095, 0.085)), 0.05),
        Step(RoundCone((0, -0.005, 0.66), (0, -0.02, 0.8), 0.072, 0.068), 0.04),
        # head: a big round skull, a muzzle with a button nose, soft cheeks
        Step(Ellipsoid((0, -0.03, 0.88), (0.16, 0.145, 0.135)), 0.05),
        Step(Ellipsoid((0, -0.15, 0.835), (0.085, 0.06, 0.055)), 0.04),
        Step(sphere(NOSE, 0.028), 0.015),
        Step(sphere((0.088, -0.1, 0.83), 0.055), 0.04),
        Step(sphere((-0.088, -0.1, 0.83), 0.055), 0.04),
    ]
    # tail: a bushy chain, thickest in the middle, curling up behind
    radii = (0.045, 0.055, 0.06, 0.05, 0.03)
    for k in range(4):
        steps.append(Step(RoundCone(TAIL_POINTS[k], TAIL_POINTS[k + 1], radii[k], radii[k + 1]), 0.03))
    steps += side_shapes(1.0) + side_shapes(-1.0)
    # eyes: big balls set into the face, each with a button pupil
    for s in (1.0, -1.0):
        steps.append(Step(sphere((s * 0.066, -0.146, 0.912), 0.047), 0.015))
        steps.append(Step(sphere((s * 0.069, -0.186, 0.915), 0.021), 0.008))
    # mouth: a smile carved under the nose
    smile = [(-0.05, -0.186, 0.818), (0.0, -0.206, 0.802), (0.05, -0.186, 0.818)]
    for a, b in zip(smile[:-1], smile[1:], strict=True):
        steps.append(Step(RoundCone(a, b, 0.011, 0.011), 0.006, carve=True))
    # flat soles to stand on the ground plane z = 0
    steps.append(Step(HalfSpace(0.0), 0.008, carve=True))
    return steps


def round_weights(weights: SkinWeights, decimals: int = 7) -> SkinWeights:
    """Weights rounded to ``decimals`` places (rows then sum to 1 within MAX_INFLUENCES·½·10^-decimals)."""
    w = np.round(weights.weight, decimals)
    return SkinWeights.from_triples(weights.vertex, weights.joint, w, weights.num_vertices, weights.num_joints)


def make_rig(spacing: float) -> Rig:
    rig = build_skeleton(joint_specs())
    vertices, faces = mesh(shape_steps(), spacing)
    rig.vertices = np.round(vertices, 6) + 0.0
    rig.faces = faces
    assert signed_volume(rig.vertices, rig.faces) > 0
    rig.weights = round_weights(bone_heat_weights(rig, max_influences=MAX_INFLUENCES))
    return rig


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "--out", type=Path, default=REPO, help="folder to write data/ and models/ into (default: the repo)"
    )
    parser.add_argument(
        "--spacing",
        type=float,
        default=DEFAULT_SPACING,
        help=f"marching-cubes grid step in metres (default {DEFAULT_SPACING}; larger = fewer vertices)",
    )
    args = parser.parse_args(argv)
    if not 0.002 <= args.spacing <= 0.05:
        parser.error(f"--spacing must be between 0.002 and 0.05 m, not {args.spacing}")
    started = time.perf_counter()
    rig = make_rig(args.spacing)
    config = write_bundle(rig, args.out / "data" / NAME, mesh_name=f"{NAME}.obj")
    model = args.out / "models" / f"{NAME}.xml"
    model.parent.mkdir(parents=True, exist_ok=True)
    write_model(rig, model)
    print(
        f"wrote {config} and {model}: {rig.num_joints} joints, {len(rig.handles)} handles, "
        f"{rig.vertices.shape[0]} vertices, {rig.faces.shape[0]} triangles in {time.perf_counter() - started:.1f} s"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
