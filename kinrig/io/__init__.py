"""Files in and out: every format kinrig reads or writes, and where its own data lives.

:mod:`~kinrig.io.bundle` (CS520 bundles), :mod:`~kinrig.io.obj`, :mod:`~kinrig.io.clip` (kinrig's clip CSV),
:mod:`~kinrig.io.bvh` (motion capture in), :mod:`~kinrig.io.bvh_export`, :mod:`~kinrig.io.gltf` (glTF 2.0 out),
:mod:`~kinrig.io.model` (MJCF out), :mod:`~kinrig.io.textfile` (line-numbered errors),
:mod:`~kinrig.io.atomic` (nothing half-written), :mod:`~kinrig.io.paths` (bundled and course data),
:mod:`~kinrig.io.progress`. Imports only :mod:`kinrig.core`.
"""
