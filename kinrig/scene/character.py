"""Load what the viewer and the renderer show: a compiled model, its rig and skinning weights.

Input is a bundle (``skin.config`` or its folder), a skinned glTF character (``.glb``/``.gltf``, read by
:func:`kinrig.io.rigs.load_rig`: weights and handles of its own) or a MODEL.xml written by ``kinrig convert``;
:func:`load_scene` also takes a robot's MJCF (:mod:`~kinrig.scene.robot`): the one place that tells them apart.

- A bundle is built with :func:`kinrig.core.mjcf.build_spec`; joint handles (``--handles``,
  :mod:`~kinrig.scene.handles`) replace the bundle's ``*IKJointIDs`` before the model is built, because the
  MJCF has one mocap target per joint handle. Vertex handles are kept in ``Character.vertex_handles``.
- A bundle without weights (the course's dragon) gets cached bone-heat weights
  (:mod:`~kinrig.scene.weights_cache`).
- A MODEL.xml carries no weights and no rotations of the rig files, so we rebuild a *stand-in* rig from it:
  the parents and rest joint positions read off the model (zero orients, offsets in world axes), the mesh
  read back from ``mesh_vert``. It has the same joint positions, which is all bone-heat weights and the
  skeleton drawing need; its weights are cached like a bundle's, keyed by the file.

The model is then staged (:mod:`~kinrig.scene.stage`): turned upright, a backdrop, the display skin and the
spare vertex-handle targets; ``Character.vertices`` is the rest mesh turned the same way.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field
from pathlib import Path

import mujoco
import numpy as np

from kinrig.core.arrays import FloatArray
from kinrig.core.errors import BundleWarning, KinrigError
from kinrig.core.mjcf import build_spec
from kinrig.core.naming import JOINTS_TEXT, RigIndex
from kinrig.core.pose import reset_to_rest
from kinrig.core.rig import Rig
from kinrig.io.rigs import is_gltf, load_rig
from kinrig.scene.display import mesh_world_vertices
from kinrig.scene.handles import HandleChoice, parse_handles
from kinrig.scene.robot import RobotScene, load_robot_scene
from kinrig.scene.stage import (
    UP_MATRIX,
    UP_QUAT,
    add_backdrop,
    add_display_skin,
    add_vertex_targets,
    centre_targets,
    stand_upright,
    upright_turn,
)
from kinrig.scene.weights_cache import bundle_files, cached_weights

#: Radius of a vertex handle's target, as a fraction of the character's size (the joint targets': 0.016).
VERTEX_TARGET_RADIUS = 0.012


@dataclass
class Character:
    """A staged model (turned upright) with its rig (the bundle's, or a stand-in rebuilt from a MODEL.xml) and
    weights; ``vertices`` is the rest mesh in the model's world frame; ``vertex_handles`` the mesh vertices
    chosen as handles at start."""

    model: mujoco.MjModel
    rig: Rig
    index: RigIndex
    source: Path
    vertices: FloatArray
    vertex_handles: list[int] = field(default_factory=list)
    #: the turn Q the model is shown with (:func:`character_turn`)
    turn: FloatArray = field(default_factory=lambda: np.eye(3))

    @property
    def handles(self) -> list[int]:
        return list(self.rig.handles)

    def size(self) -> float:
        return self.rig.size()


def rig_from_model(model: mujoco.MjModel) -> Rig:
    """The stand-in rig of a kinrig MJCF: parents, rest joint positions, mesh, handles (module docstring)."""
    index = RigIndex.from_model(model)
    data = mujoco.MjData(model)
    reset_to_rest(model, data)
    positions = data.xpos[index.body].copy()
    joint_of_body = {int(b): j for j, b in enumerate(index.body)}
    parents = np.array([joint_of_body.get(int(model.body_parentid[b]), -1) for b in index.body], dtype=np.int64)
    offsets = positions - np.where(parents[:, None] >= 0, positions[parents.clip(0)], 0.0)
    zeros = np.zeros_like(positions)
    if index.mesh < 0:
        raise KinrigError("the model has no 'skin' mesh to show (write it with 'kinrig convert' without --no-mesh)")
    vertices, faces = mesh_world_vertices(model, index.mesh)
    return Rig(
        parents,
        offsets,
        zeros,
        zeros.copy(),
        ["xyz"] * parents.size,
        vertices,
        faces,
        None,
        [h for h in index.handles if h >= 0],
        list(index.names),
    )


def character_turn(rig: Rig, source: str | Path) -> tuple[FloatArray, FloatArray]:
    """(matrix, quaternion) of the turn Q that shows the character upright: a glTF's world is y-up by the format's
    definition (Q = +90° about x, whatever its shape); any other by :func:`~kinrig.scene.stage.upright_turn`."""
    return (UP_MATRIX, UP_QUAT) if is_gltf(source) else upright_turn(rig.vertices)


def _staged(spec: mujoco.MjSpec, rig: Rig, source: Path, vertex_handles: list[int]) -> Character:
    turn, quat = character_turn(rig, source)
    stand_upright(spec, turn, quat)
    vertices = rig.vertices @ turn.T
    add_backdrop(spec)
    add_display_skin(spec, vertices, rig.faces)
    add_vertex_targets(spec, VERTEX_TARGET_RADIUS * rig.size(), vertices.mean(axis=0))
    centre_targets(spec)
    model = spec.compile()
    return Character(model, rig, RigIndex.from_model(model), source, vertices, vertex_handles, turn)


def load_character(
    path: str | Path,
    handles: HandleChoice | list[int] | str | None = None,
    verbose: bool = True,
    limits: str | Path | None = None,
) -> Character:
    """The character in ``path`` (a skin.config, its folder, a .glb/.gltf, or a MODEL.xml), weights included;
    ``handles`` as :func:`~kinrig.scene.handles.parse_handles` reads them (a string), parsed, or joint ids;
    ``limits`` a joint info file (:func:`kinrig.io.rigs.load_rig`; not for a MODEL.xml, whose limits are built in)."""
    path = Path(path)
    if path.suffix.lower() == ".xml":
        if limits is not None:
            raise KinrigError(f"--limits needs a skin.config or a glTF: the limits of {path.name} are built in")
        if not path.exists():
            raise KinrigError(f"{path}: model file not found")
        try:
            spec = mujoco.MjSpec.from_file(str(path))
            rig = rig_from_model(spec.compile())  # as written (y-up): weights do not depend on the frame
        except ValueError as err:
            raise KinrigError(f"{path}: not a kinrig model MuJoCo can load ({err})") from None
        choice = _choice(handles, rig)
        if choice.joints:
            raise KinrigError(
                f"--handles with joint ids needs a skin.config: the targets of {path.name} are built in "
                "(pass the bundle instead, or convert it again)"
            )
        rig.weights = cached_weights(rig, [path], verbose)
        return _staged(spec, rig, path, choice.vertices)
    config = path / "skin.config" if path.is_dir() else path
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", BundleWarning)  # a missing weights file: we make weights below
        rig = load_rig(config, limits)
    choice = _choice(handles, rig)
    if choice.joints:
        rig.handles = list(choice.joints)
    if not rig.handles and not choice.vertices:
        raise KinrigError(f"{config}: the bundle names no IK handles (*IKJointIDs); give some with --handles")
    if rig.weights is None:
        rig.weights = cached_weights(rig, bundle_files(config), verbose)
    spec, _ = build_spec(rig)
    return _staged(spec, rig, config, choice.vertices)


def is_robot_file(path: str | Path) -> bool:
    """A ``.xml`` that is not a kinrig model (none of its custom texts ``kinrig_joints``, no body ``joint_0``):
    a user's robot MJCF. A file MuJoCo cannot parse counts as one (the robot loader says what is wrong)."""
    path = Path(path)
    if path.suffix.lower() != ".xml" or not path.is_file():
        return False
    try:
        spec = mujoco.MjSpec.from_file(str(path))
    except ValueError:
        return True
    return not (any(text.name == JOINTS_TEXT for text in spec.texts) or spec.body("joint_0") is not None)


def load_scene(
    path: str | Path,
    handles: HandleChoice | list[int] | str | None = None,
    verbose: bool = True,
    limits: str | Path | None = None,
) -> Character | RobotScene:
    """What ``view``, ``render`` and ``export`` show: a robot MJCF (:func:`is_robot_file`) as a
    :class:`~kinrig.scene.robot.RobotScene`, anything else as :func:`load_character` loads it."""
    if is_robot_file(path):
        if handles is not None:
            raise KinrigError(f"{path}: --handles is not supported on a robot model here")
        if limits is not None:
            raise KinrigError(f"{path}: --limits is for a skin.config or a glTF; a robot's ranges are in its file")
        return load_robot_scene(path)
    return load_character(path, handles, verbose, limits)


def _choice(handles: HandleChoice | list[int] | str | None, rig: Rig) -> HandleChoice:
    if handles is None:
        return HandleChoice()
    if isinstance(handles, str):
        return parse_handles(handles, rig.num_joints, rig.vertices.shape[0])
    if isinstance(handles, HandleChoice):
        return handles
    return HandleChoice(joints=[int(h) for h in handles])
