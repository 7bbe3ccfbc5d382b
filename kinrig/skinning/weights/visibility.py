"""Does a straight segment stay inside the mesh? Ray casting against the mesh with MuJoCo's ``mj_rayMesh``.

Baran & Popović attach a vertex only to a bone it can "see": the segment from the vertex to the closest point
of the bone must not cross the surface. A vertex on the side of the body that faces a nearby limb is closer
to that limb's bone than to its own, but the segment to the limb leaves the body and enters the limb, so the
test rejects it. We cast each segment as a ray from the vertex (moved a hair along the segment, so the
vertex's own triangles do not count) and call it blocked if the mesh is hit before the bone.

MuJoCo does the ray-triangle work (``mj_ray``: a bounding-volume hierarchy over the triangles), so the mesh is
compiled into a one-geom model first. Its compiler may refuse a
mesh (too few distinct vertices, all in a plane): :func:`mesh_raycaster` then returns None and callers treat
every segment as visible.
"""

from __future__ import annotations

from collections.abc import Callable

import mujoco
import numpy as np

from kinrig.core.rig import FloatArray, IntArray

#: The ray starts this fraction of the segment away from the vertex, and a hit must come before 1 − this.
SEGMENT_MARGIN = 1e-4

Raycaster = Callable[[FloatArray, FloatArray], "np.ndarray"]


def mesh_raycaster(vertices: FloatArray, faces: IntArray) -> Raycaster | None:
    """A function ``blocked(starts (K,3), ends (K,3)) -> (K,) bool`` for this mesh, or None if MuJoCo cannot
    compile the mesh."""
    used = np.unique(faces)
    if used.size < 4:
        return None
    spec = mujoco.MjSpec()
    mesh = spec.add_mesh()
    mesh.name = "surface"
    # only referenced vertices: MuJoCo refuses unused ones in some versions, and they cannot block a ray
    remap = np.full(vertices.shape[0], -1, dtype=np.int64)
    remap[used] = np.arange(used.size)
    mesh.uservert = vertices[used].ravel().tolist()
    mesh.userface = remap[faces].ravel().tolist()
    mesh.inertia = mujoco.mjtMeshInertia.mjMESH_INERTIA_SHELL  # any surface, open or closed
    geom = spec.worldbody.add_geom()
    geom.type = mujoco.mjtGeom.mjGEOM_MESH
    geom.meshname = "surface"
    try:
        model = spec.compile()
    except ValueError:
        return None
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    # mj_ray aborts the process on a (near) zero vector; such a vertex sits on its bone and sees it
    shortest = max(1e-9 * float(np.linalg.norm(np.ptp(vertices[used], axis=0))), 1e-14)

    def blocked(starts: FloatArray, ends: FloatArray) -> np.ndarray:
        segments = np.asarray(ends, dtype=np.float64) - starts
        origins = starts + SEGMENT_MARGIN * segments
        hits = np.full(segments.shape[0], -1.0)
        geom = np.zeros(1, dtype=np.int32)
        for k in np.flatnonzero(np.linalg.norm(segments, axis=1) > shortest):
            # vec = the segment, so the returned distance is a fraction of the segment
            hits[k] = mujoco.mj_ray(model, data, origins[k], segments[k], None, 1, -1, geom)
        return (hits >= 0.0) & (hits < 1.0 - 2.0 * SEGMENT_MARGIN)

    return blocked
