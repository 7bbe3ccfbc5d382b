"""The packages' imports point one way: commands → (viewer | render | retarget | servo | scene) → (ik | skinning)
→ io → core. Read from the source (every ``import`` and ``from … import``, also those inside functions)."""

from __future__ import annotations

import ast
from pathlib import Path

import kinrig

ROOT = Path(kinrig.__file__).parent

#: each layer and the layers it may import from (besides itself)
ALLOWED: dict[str, set[str]] = {
    "core": set(),
    "io": {"core"},
    "ik": {"io", "core"},
    "skinning": {"io", "core"},
    "retarget": {"ik", "skinning", "io", "core"},
    "servo": {"io", "core"},
    "scene": {"ik", "skinning", "io", "core"},
    "render": {"scene", "ik", "skinning", "io", "core"},
    "viewer": {"scene", "render", "servo", "ik", "skinning", "io", "core"},
    "commands": {"viewer", "render", "retarget", "servo", "scene", "ik", "skinning", "io", "core"},
}
#: top-level modules of the package itself and where they sit
TOP = {"__init__": "commands", "__main__": "commands", "cli": "commands", "_version": "core", "_moved": "core"}


def layer_of(module: str) -> str | None:
    """The layer of a dotted kinrig module name (None for a module outside kinrig)."""
    parts = module.split(".")
    if parts[0] != "kinrig":
        return None
    if len(parts) == 1:
        return "commands"  # ``from kinrig import …``: the package's public face, the top
    return TOP.get(parts[1], parts[1])


def imports(path: Path) -> list[tuple[int, str]]:
    tree = ast.parse(path.read_text(), filename=str(path))
    found: list[tuple[int, str]] = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found += [(node.lineno, alias.name) for alias in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            found.append((node.lineno, node.module))
    return found


def test_every_module_belongs_to_a_layer() -> None:
    for path in ROOT.rglob("*.py"):
        module = ".".join(("kinrig", *path.relative_to(ROOT).with_suffix("").parts))
        assert layer_of(module) in ALLOWED, f"{path}: in no layer"


def test_imports_point_down_the_layers() -> None:
    wrong = []
    for path in sorted(ROOT.rglob("*.py")):
        module = ".".join(("kinrig", *path.relative_to(ROOT).with_suffix("").parts))
        own = layer_of(module)
        assert own is not None
        for line, target in imports(path):
            other = layer_of(target)
            if other is not None and other != own and other not in ALLOWED[own]:
                wrong.append(f"{path.relative_to(ROOT.parent)}:{line}: {own} imports {target} ({other})")
    assert not wrong, "\n".join(wrong)


def test_the_rule_sees_a_wrong_import(tmp_path: Path) -> None:
    source = tmp_path / "m.py"
    source.write_text("def f():\n    from kinrig.viewer.app import view\n")
    assert [layer_of(target) for _, target in imports(source)] == ["viewer"]
    assert "viewer" not in ALLOWED["core"] and "commands" not in ALLOWED["viewer"]
