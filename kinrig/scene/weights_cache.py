"""Bone-heat weights for characters that come without any, computed once and cached.

The cache lives under ``$KINRIG_CACHE_DIR`` (default ``$XDG_CACHE_HOME/kinrig`` or ``~/.cache/kinrig``), never
next to the bundle; an entry is keyed by a SHA-256 of the character's files and of the weights method's own
source, so a changed bundle or algorithm never serves stale weights.
"""

from __future__ import annotations

import hashlib
import os
import sys
from pathlib import Path

from kinrig.core.errors import BundleError
from kinrig.core.rig import Rig, SkinWeights
from kinrig.io.bundle import read_config, read_weights, write_weights

#: Bone-heat influences kept per vertex for bundles without weights.
MAX_INFLUENCES = 4


def cache_dir() -> Path:
    explicit = os.environ.get("KINRIG_CACHE_DIR")
    if explicit:
        return Path(explicit)
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "kinrig"


def _files_digest(paths: list[Path], extra: str) -> str:
    digest = hashlib.sha256(extra.encode())
    for path in paths:
        digest.update(path.name.encode())
        digest.update(path.read_bytes())
    return digest.hexdigest()[:24]


def bundle_files(config: Path) -> list[Path]:
    """The files of a bundle its weights depend on: skin.config, mesh, hierarchy, rest transforms."""
    entries = read_config(config)
    keys = ("meshFilename", "jointHierarchyFilename", "jointRestTransformsFilename")
    return [config] + [config.parent / entries[k][0] for k in keys]


def cached_weights(rig: Rig, key_files: list[Path], verbose: bool = True) -> SkinWeights:
    """Bone-heat weights of ``rig``, read from the cache when the files hashed to the same key before."""
    method_files = sorted((Path(__file__).resolve().parent.parent / "skinning" / "weights").glob("*.py"))
    key = _files_digest([*key_files, *method_files], f"bone-heat max_influences={MAX_INFLUENCES}")
    path = cache_dir() / "weights" / f"{key}.txt"
    if path.exists():
        try:
            return read_weights(path, rig.vertices.shape[0], rig.num_joints)
        except BundleError:
            pass  # a damaged cache entry: compute again and overwrite it
    from kinrig.skinning.weights import bone_heat_weights  # scipy factorisation: only when needed

    if verbose:
        print(f"kinrig: computing bone-heat weights for {key_files[0]} (cached in {path})", file=sys.stderr)
    weights = bone_heat_weights(rig, max_influences=MAX_INFLUENCES)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        write_weights(path, weights)
    except OSError as err:  # a read-only home still gets a working viewer
        print(f"kinrig: warning: cannot cache weights in {path}: {err.strerror}", file=sys.stderr)
    return weights
