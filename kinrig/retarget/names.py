"""The joint-name table, kept importable here for retargeting; it lives in :mod:`kinrig.core.names`, where the
robot reader (:mod:`kinrig.io.robot`) shares it."""

from __future__ import annotations

from kinrig.core.names import (
    FALLBACK,
    LEG_PARTS,
    LIMB_ENDS,
    PAIR_PARTS,
    SIDED,
    UNSIDED,
    base_name,
    find_part,
    parse_name,
    split_side,
)

__all__ = [
    "FALLBACK",
    "LEG_PARTS",
    "LIMB_ENDS",
    "PAIR_PARTS",
    "SIDED",
    "UNSIDED",
    "base_name",
    "find_part",
    "parse_name",
    "split_side",
]
