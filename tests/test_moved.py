"""The module paths from before the layered layout still import, warn, and are the new modules themselves."""

from __future__ import annotations

import importlib
import sys

import pytest

from kinrig._moved import MOVED


@pytest.mark.parametrize("old", sorted(MOVED))
def test_an_old_path_is_the_new_module_with_a_warning(old: str) -> None:
    sys.modules.pop(old, None)
    with pytest.warns(DeprecationWarning, match=f"{old} is now {MOVED[old]}"):
        module = importlib.import_module(old)
    assert module is importlib.import_module(MOVED[old])


def test_the_readme_example_imports_still_work_from_the_old_paths() -> None:
    sys.modules.pop("kinrig.pose", None)
    with pytest.warns(DeprecationWarning):
        from kinrig.pose import reset_to_rest  # type: ignore[import-not-found,unused-ignore]
    from kinrig.core.pose import reset_to_rest as new

    assert reset_to_rest is new
