"""A user's MuJoCo robot model (MJCF) read as it is: compiled, and described as a rig.

:func:`load_robot` reads the file through ``mujoco.MjSpec.from_file`` (the file on disk is never edited; meshes
and includes resolve relative to it, as MuJoCo does), compiles it and returns a :class:`Robot`:

* the root: a free joint on a body under the world (``free``), or a fixed base;
* the movable joints: hinges (any axis), balls and slides, each with its range when the file limits it
  (``jnt_limited``; ``range`` in radians for hinges and balls, model units for slides), else none;
* the body tree (each body's parent), the actuators and what each drives;
* the posture: the keyframe named ``home``, ``stand`` (or ``standing``), else the first keyframe, else ``qpos0``.

Bad input is one line naming the file with MuJoCo's own message (:class:`~kinrig.core.errors.InputError`): a
missing file, an XML syntax error, an unknown attribute, a missing mesh, a model without a movable joint.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from kinrig.core.arrays import FloatArray
from kinrig.core.errors import InputError

#: Keyframe names taken as the robot's rest posture, best first (else the first keyframe, else qpos0).
POSTURE_KEYS = ("home", "stand", "standing", "rest")
#: MuJoCo's joint types by their MJCF names.
JOINT_KINDS = {
    int(mujoco.mjtJoint.mjJNT_FREE): "free",
    int(mujoco.mjtJoint.mjJNT_BALL): "ball",
    int(mujoco.mjtJoint.mjJNT_SLIDE): "slide",
    int(mujoco.mjtJoint.mjJNT_HINGE): "hinge",
}


@dataclass(frozen=True)
class RobotJoint:
    """A movable joint: ``kind`` hinge / ball / slide, ``axis`` in its body's frame, ``range`` or None."""

    id: int
    name: str
    kind: str
    body: str
    axis: tuple[float, float, float]
    range: tuple[float, float] | None


@dataclass(frozen=True)
class Robot:
    """A compiled robot model and what kinrig reads from it (see the module docstring)."""

    path: Path
    model: mujoco.MjModel
    root_body: int
    root_joint: str | None  # the free joint's name ("" when unnamed); None for a fixed base
    joints: list[RobotJoint]
    actuators: list[tuple[str, str]]  # (actuator, the joint or body it drives)
    posture_name: str  # "keyframe 'home'", "keyframe 0", "qpos0"
    posture: FloatArray  # qpos of the posture

    @property
    def body_names(self) -> list[str]:
        return [body_name(self.model, b) for b in range(self.model.nbody)]

    @property
    def parents(self) -> list[int]:
        return [int(p) for p in self.model.body_parentid]

    def children(self, body: int) -> list[int]:
        return [b for b in range(1, self.model.nbody) if self.model.body_parentid[b] == body and b != body]

    def body_id(self, name: str) -> int | None:
        found = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, name)
        return None if found < 0 else int(found)

    def posed(self) -> mujoco.MjData:
        """MjData at the posture, kinematics computed (``xpos``/``xmat`` of every body)."""
        data = mujoco.MjData(self.model)
        data.qpos[:] = self.posture
        mujoco.mj_kinematics(self.model, data)
        return data


def body_name(model: mujoco.MjModel, body: int) -> str:
    """A body's name, ``body<i>`` when it has none (the world is ``world``)."""
    return mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, body) or f"body{body}"


def mujoco_message(err: BaseException) -> str:
    """MuJoCo's multi-line complaint as one line."""
    lines = [line.strip() for line in str(err).splitlines() if line.strip()]
    return "; ".join(lines) or type(err).__name__


def bodies_in_id_order(spec: mujoco.MjSpec) -> list[mujoco.MjsBody]:
    """The bodies of ``spec`` in the compiled model's body id order (the world first, then depth first, children
    in file order). ``MjSpec.bodies`` is that order in MuJoCo 4 but breadth first in MuJoCo 3.3."""
    order: list[mujoco.MjsBody] = []
    stack = [spec.worldbody]
    while stack:
        body = stack.pop()
        order.append(body)
        stack.extend(reversed(list(body.bodies)))
    return order


def delete_element(spec: mujoco.MjSpec, element: object) -> None:
    """Remove ``element`` (a geom, mesh, joint, keyframe …) from ``spec``: ``MjSpec.delete`` where MuJoCo has it
    (MuJoCo 4), else the element's own ``delete`` (MuJoCo 3.3, which has no ``MjSpec.delete``)."""
    if hasattr(spec, "delete"):
        spec.delete(element)
    else:
        element.delete()  # type: ignore[attr-defined]


def read_spec(
    path: str | Path, edit: Callable[[mujoco.MjSpec], None] | None = None
) -> tuple[mujoco.MjSpec, mujoco.MjModel]:
    """``MjSpec.from_file(path)`` and its compiled model; a missing file or MuJoCo's complaint as one InputError
    line. ``edit`` changes the spec before it is compiled (what kinrig adds at load time; the file is not
    touched)."""
    path = Path(path)
    if not path.is_file():
        raise InputError(path, "no such file" if not path.exists() else "not a file")
    try:
        spec = mujoco.MjSpec.from_file(str(path))
        if edit is not None:
            edit(spec)
        return spec, spec.compile()
    except (ValueError, mujoco.FatalError) as err:
        raise InputError(path, f"MuJoCo cannot load it: {mujoco_message(err)}") from None


def compile_robot(path: str | Path, edit: Callable[[mujoco.MjSpec], None] | None = None) -> mujoco.MjModel:
    """``MjSpec.from_file(path).compile()``, ``edit`` applied first (:func:`read_spec`)."""
    return read_spec(path, edit)[1]


def describe(path: str | Path, model: mujoco.MjModel) -> Robot:
    """The :class:`Robot` of a compiled ``model`` read from ``path``; InputError when nothing can move."""
    path = Path(path)
    root_joint: str | None = None
    joints: list[RobotJoint] = []
    for j in range(model.njnt):
        kind = JOINT_KINDS[int(model.jnt_type[j])]
        name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, j) or ""
        body = int(model.jnt_bodyid[j])
        if kind == "free":
            if model.body_parentid[body] == 0 and root_joint is None:
                root_joint = name
            continue
        limited = bool(model.jnt_limited[j])
        joints.append(
            RobotJoint(
                id=j,
                name=name or f"joint{j}",
                kind=kind,
                body=body_name(model, body),
                axis=(float(model.jnt_axis[j][0]), float(model.jnt_axis[j][1]), float(model.jnt_axis[j][2])),
                range=(float(model.jnt_range[j][0]), float(model.jnt_range[j][1])) if limited else None,
            )
        )
    if not joints:
        kinds = sorted({JOINT_KINDS[int(t)] for t in model.jnt_type})
        found = f"{model.njnt} joint(s): {', '.join(kinds)}" if model.njnt else "no joints"
        raise InputError(
            path, f"no movable joint (hinge, ball or slide) to pose; found {model.nbody - 1} bodies, {found}"
        )
    return Robot(
        path=path,
        model=model,
        root_body=_root_body(model),
        root_joint=root_joint,
        joints=joints,
        actuators=_actuators(model),
        posture_name=(posture := _posture(model))[0],
        posture=posture[1],
    )


def load_robot(path: str | Path) -> Robot:
    """Read, compile and describe the MJCF at ``path`` (see the module docstring)."""
    return describe(path, compile_robot(path))


def _root_body(model: mujoco.MjModel) -> int:
    """The body under the world that carries the most bodies (the robot, not a floor or a prop)."""
    size = np.ones(model.nbody, dtype=int)
    for b in range(model.nbody - 1, 0, -1):
        size[model.body_parentid[b]] += size[b]
    tops = [b for b in range(1, model.nbody) if model.body_parentid[b] == 0]
    return max(tops, key=lambda b: (size[b], -b)) if tops else 0


def _actuators(model: mujoco.MjModel) -> list[tuple[str, str]]:
    found = []
    for a in range(model.nu):
        name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_ACTUATOR, a) or f"actuator{a}"
        target = int(model.actuator_trnid[a][0])
        kind = int(model.actuator_trntype[a])
        if kind in (int(mujoco.mjtTrn.mjTRN_JOINT), int(mujoco.mjtTrn.mjTRN_JOINTINPARENT)):
            what = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, target) or f"joint{target}"
        elif kind == int(mujoco.mjtTrn.mjTRN_BODY):
            what = body_name(model, target)
        else:
            what = mujoco.mjtTrn(kind).name.removeprefix("mjTRN_").lower()
        found.append((name, what))
    return found


def _posture(model: mujoco.MjModel) -> tuple[str, FloatArray]:
    names = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_KEY, k) or "" for k in range(model.nkey)]
    for wanted in POSTURE_KEYS:
        if wanted in names:
            k = names.index(wanted)
            return f"keyframe '{wanted}'", np.array(model.key_qpos[k], dtype=float)
    if model.nkey:
        label = f"keyframe '{names[0]}'" if names[0] else "keyframe 0 (unnamed)"
        return label, np.array(model.key_qpos[0], dtype=float)
    return "qpos0 (no keyframe)", np.array(model.qpos0, dtype=float)
