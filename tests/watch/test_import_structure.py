"""watch/ reads LeRobot through public names only, and its modules import no cycle."""

import ast
from pathlib import Path

WATCH = Path(__file__).resolve().parents[2] / "calibra_engine" / "watch"
# what watch/ may import from calibra_engine.formats: the public modules, public names
INTERNAL = ("calibra_engine.formats.lerobot.layout", "calibra_engine.formats.lerobot.arrow_columns")


def _imports(path: Path) -> list[tuple[str, list[str]]]:
    found = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.module:
            found.append((node.module, [alias.name for alias in node.names]))
        elif isinstance(node, ast.Import):
            found += [(alias.name, []) for alias in node.names]
    return found


def test_watch_uses_only_public_format_names():
    for path in sorted(WATCH.glob("*.py")):
        for module, names in _imports(path):
            if not module.startswith("calibra_engine.formats"):
                continue
            parts = module.split(".")
            assert not any(p.startswith("_") for p in parts), f"{path.name} imports {module}"
            assert module not in INTERNAL, f"{path.name} imports {module}"
            assert not [n for n in names if n.startswith("_")], f"{path.name}: {module} {names}"


def test_watch_modules_import_no_cycle():
    graph = {
        path.stem: {
            module.rsplit(".", 1)[1]
            for module, _ in _imports(path)
            if module.startswith("calibra_engine.watch.")
        }
        for path in WATCH.glob("*.py")
    }

    def reaches(start: str, target: str, seen: set[str]) -> bool:
        for child in graph.get(start, ()):
            if child == target or (child not in seen and reaches(child, target, seen | {child})):
                return True
        return False

    cycles = [name for name in graph if reaches(name, name, {name})]
    assert cycles == []
