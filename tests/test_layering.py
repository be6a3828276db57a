"""The layer table of docs/architecture.md holds: every module of wpl_mbd is in one layer, and no
module imports a module of a higher layer (absolute and relative imports, those inside functions too)."""

from __future__ import annotations

import ast
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
ARCHITECTURE = ROOT / "docs" / "architecture.md"


def parse_layers(text: str) -> dict[str, int]:
    """``{path: layer}`` from the table of the ``## Layers`` section (paths: backticked ``wpl_mbd/...``
    in the second column; a folder ends with ``/``)."""
    section = text.split("\n## Layers\n", 1)[1].split("\n## ", 1)[0]
    layers: dict[str, int] = {}
    for line in section.splitlines():
        m = re.match(r"^\|\s*(\d+)\s*\|([^|]*)\|", line)
        if not m:
            continue
        for path in re.findall(r"`(wpl_mbd/[^`]*)`", m.group(2)):
            assert path not in layers, f"{path} is in two rows of the layer table"
            layers[path] = int(m.group(1))
    return layers


def layer_of(path: str, layers: dict[str, int]) -> int | None:
    """The layer of the file ``path`` (``wpl_mbd/...py``): its own row, else its innermost listed folder's."""
    if path in layers:
        return layers[path]
    folders = [p for p in layers if p.endswith("/") and path.startswith(p)]
    return layers[max(folders, key=len)] if folders else None


def _module_file(root: Path, module: str) -> str | None:
    """The file (relative to ``root``'s parent) of the dotted ``module``, if it is one of the package."""
    base = root.parent / Path(*module.split("."))
    for path in (base.with_suffix(".py"), base / "__init__.py"):
        if path.is_file():
            return path.relative_to(root.parent).as_posix()
    return None


def imports_of(root: Path, file: Path) -> list[tuple[int, str, str | None]]:
    """(line, dotted module, its file) of every import of a module of the package ``root`` in ``file``;
    ``from X import name`` counts as an import of ``X.name`` where that is a module, else of ``X``."""
    rel = file.relative_to(root.parent).with_suffix("")
    package = list(rel.parts[:-1])  # of a module and of a package's __init__ alike
    found = []
    for node in ast.walk(ast.parse(file.read_text(), str(file))):
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package[: len(package) - (node.level - 1)]
                module = ".".join(base + ([node.module] if node.module else []))
            else:
                module = node.module or ""
            targets = [f"{module}.{a.name}" if _module_file(root, f"{module}.{a.name}") else module for a in node.names]
        else:
            continue
        for target in targets:
            if target == root.name or target.startswith(root.name + "."):
                found.append((node.lineno, target, _module_file(root, target)))
    return found


def layering_problems(root: Path, layers: dict[str, int]) -> list[str]:
    """One line per module of ``root`` in no layer, per import of an unknown module, per upward import."""
    problems = []
    for file in sorted(root.rglob("*.py")):
        path = file.relative_to(root.parent).as_posix()
        layer = layer_of(path, layers)
        if layer is None:
            problems.append(f"{path} is in no layer of the table")
            continue
        for line, module, target in imports_of(root, file):
            if target is None:
                problems.append(f"{path}:{line} imports {module}, which is no module of {root.name}")
                continue
            imported = layer_of(target, layers)
            if imported is not None and imported > layer:
                problems.append(f"{path}:{line} (layer {layer}) imports {module} ({target}, layer {imported})")
    return problems


def test_every_module_is_in_a_layer_and_imports_none_above_it():
    layers = parse_layers(ARCHITECTURE.read_text())
    assert layers, "no layer table under '## Layers' in docs/architecture.md"
    problems = layering_problems(ROOT / "wpl_mbd", layers)
    assert not problems, "\n".join(problems)


def test_the_checker_reports_an_upward_import_an_unknown_module_and_a_module_in_no_layer(tmp_path):
    root = tmp_path / "wpl_mbd"
    (root / "low").mkdir(parents=True)
    (root / "__init__.py").write_text("")
    (root / "low" / "__init__.py").write_text("from . import a\n")
    (root / "low" / "a.py").write_text("import json\n\n\ndef f():\n    from ..high import g\n    return g\n")
    (root / "low" / "b.py").write_text("from wpl_mbd import high, version\nimport wpl_mbd.low.a\nfrom .gone import x\n")
    (root / "high.py").write_text("from .low.a import f\n\n\ndef g():\n    return f\n")
    (root / "orphan.py").write_text("")
    table = (
        "# x\n\n## Layers\n\n| layer | modules | job |\n|---|---|---|\n"
        "| 0 | `wpl_mbd/__init__.py` | |\n| 1 | `wpl_mbd/low/` | |\n| 2 | `wpl_mbd/high.py` | |\n\n## Next\n"
        "| 0 | `wpl_mbd/orphan.py` | |\n"
    )
    layers = parse_layers(table)
    assert layers == {"wpl_mbd/__init__.py": 0, "wpl_mbd/low/": 1, "wpl_mbd/high.py": 2}
    assert layering_problems(root, layers) == [
        "wpl_mbd/low/a.py:5 (layer 1) imports wpl_mbd.high (wpl_mbd/high.py, layer 2)",
        "wpl_mbd/low/b.py:1 (layer 1) imports wpl_mbd.high (wpl_mbd/high.py, layer 2)",
        "wpl_mbd/low/b.py:3 imports wpl_mbd.low.gone, which is no module of wpl_mbd",
        "wpl_mbd/orphan.py is in no layer of the table",
    ]
