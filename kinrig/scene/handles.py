"""The ``--handles`` option of ``kinrig view`` and ``kinrig render``: joint ids and mesh vertices.

``"15,19,v1234"``: joints 15 and 19 (their sites are the handles) and mesh vertex 1234 (moved through its skin
weights, :class:`kinrig.ik.VertexHandle`). Joint handles replace the bundle's ``*IKJointIDs``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from kinrig.core.errors import KinrigError


@dataclass
class HandleChoice:
    """Parsed ``--handles``: joint ids and vertex ids, each in the order given."""

    joints: list[int] = field(default_factory=list)
    vertices: list[int] = field(default_factory=list)


def parse_handles(text: str, num_joints: int, num_vertices: int | None = None) -> HandleChoice:
    """``"15,19,v1234"`` → joints [15, 19], vertices [1234]; ids in range, no repeats (module docstring).
    ``num_vertices`` None: vertex handles are refused."""
    choice = HandleChoice()
    for part in (p.strip() for p in text.split(",")):
        if not part:
            continue
        vertex = part[:1].lower() == "v"
        try:
            number = int(part[1:] if vertex else part)
        except ValueError:
            raise KinrigError(
                f"--handles: {part!r} is neither a joint id nor a vertex v<N> (e.g. 15,19,v1234)"
            ) from None
        if vertex:
            if num_vertices is None:
                raise KinrigError(f"--handles: vertex handle {part} needs a character with a skinned mesh")
            if not 0 <= number < num_vertices:
                raise KinrigError(f"--handles: vertex {number} is out of range 0..{num_vertices - 1}")
            choice.vertices.append(number)
        else:
            if not 0 <= number < num_joints:
                raise KinrigError(f"--handles: joint id {number} is out of range 0..{num_joints - 1}")
            choice.joints.append(number)
    if not choice.joints and not choice.vertices:
        raise KinrigError("--handles: give at least one joint id or vertex")
    if len(set(choice.joints)) != len(choice.joints) or len(set(choice.vertices)) != len(choice.vertices):
        raise KinrigError(f"--handles: {text!r} repeats a handle")
    return choice
