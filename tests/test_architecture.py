"""The imports go one way (docs/architecture.md): a package may import only the floors below it."""

from __future__ import annotations

import ast
from collections import defaultdict
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

#: What each layer may import of ours (besides itself).  The rooms of ``sil`` are layers too.
_BASE = {"interfaces", "controller", "fmu", "bridge"}
ALLOWED: dict[str, set[str]] = {
    "interfaces": set(),
    "controller": {"interfaces"},
    "fmu": {"interfaces"},
    "bridge": {"interfaces"},
    "sil.experiment": _BASE,
    "sil.wire": _BASE | {"sil.experiment"},
    "sil.simulation": _BASE | {"sil.experiment", "sil.wire"},
    "sil.logs": _BASE | {"sil.experiment", "sil.wire", "sil.simulation"},
    "sil.processes": _BASE | {"sil.experiment", "sil.wire", "sil.simulation", "sil.logs"},
    "sil.mavlink": _BASE | {"sil.experiment", "sil.wire", "sil.simulation", "sil.logs",
                            "sil.processes"},
    "sil.bench": _BASE | {"sil.experiment", "sil.wire", "sil.simulation", "sil.logs",
                          "sil.processes"},
    "sil.study": _BASE | {"sil.experiment", "sil.wire", "sil.simulation", "sil.logs",
                          "sil.processes"},
    "sil.cli": _BASE | {"sil.experiment", "sil.wire", "sil.simulation", "sil.logs",
                        "sil.processes", "sil.mavlink", "sil.bench", "sil.study"},
}
OURS = ("interfaces", "controller", "fmu", "bridge", "sil")


def _layer(module: str) -> str | None:
    for layer in sorted(ALLOWED, key=len, reverse=True):
        if module == layer or module.startswith(layer + "."):
            return layer
    return None


def _modules() -> dict[str, Path]:
    out = {}
    for top in OURS:
        for path in (ROOT / top).rglob("*.py"):
            parts = list(path.relative_to(ROOT).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            out[".".join(parts)] = path
    return out


def _imports(path: Path) -> set[str]:
    """Every module of ours that ``path`` imports, at the top or inside a function."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            found.add(node.module)
            found.update(f"{node.module}.{alias.name}" for alias in node.names)
    return {name for name in found if name.split(".")[0] in OURS}


def test_every_module_belongs_to_a_layer() -> None:
    homeless = [m for m in _modules() if m != "sil" and _layer(m) is None]
    assert homeless == [], f"modules outside the rooms of docs/architecture.md: {homeless}"


def test_imports_point_down_only() -> None:
    modules = _modules()
    wrong = []
    for module, path in modules.items():
        layer = _layer(module)
        if layer is None:
            continue
        for name in _imports(path):
            target = _layer(name)
            if target is None or target == layer:
                continue
            if target not in ALLOWED[layer]:
                wrong.append(f"{module} imports {name} ({layer} -> {target})")
    assert wrong == [], "\n".join(wrong)


def test_no_two_modules_import_each_other() -> None:
    modules = _modules()
    graph: dict[str, set[str]] = defaultdict(set)
    for module, path in modules.items():
        graph[module] = {name for name in _imports(path) if name in modules and name != module}
    pairs = sorted({tuple(sorted((a, b))) for a in graph for b in graph[a]
                    if a in graph.get(b, set()) and a not in ("sil",)})
    # a package's __init__ importing its own module is not a cycle of the design
    pairs = [p for p in pairs if not (p[1].startswith(p[0] + ".") or p[0].startswith(p[1] + "."))]
    assert pairs == [], f"modules that import each other: {pairs}"
