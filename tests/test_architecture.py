"""The layering of docs/architecture.md, checked on the source: every import statement, at module
level or inside a function, is an arrow; arrows between the three packages point down (``eval`` ->
``reward_learning`` -> ``prefdata``), and no modules import each other in a circle. Type-only imports
under ``if TYPE_CHECKING`` count as arrows for both rules: a circle a type checker walks is a circle in
the design, whether or not it runs."""

from __future__ import annotations

import ast
import re
import shutil
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
LAYERS = {"prefdata": 0, "reward_learning": 1, "eval": 2, "bench": 3}


def module_files(root: Path = ROOT) -> dict[str, Path]:
    files = {}
    for package in LAYERS:
        for path in sorted((root / package).rglob("*.py")):
            parts = path.relative_to(root).with_suffix("").parts
            files[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = path
    return files


def imports_of(name: str, path: Path, modules: set[str]) -> list[tuple[str, int]]:
    """(imported module, line) for every import statement anywhere in the file, resolved to the
    project's modules (``from a import b`` names module ``a.b`` when that is a module). Imports under
    ``if TYPE_CHECKING:`` are found like any other."""
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found = []
    tree = ast.parse(path.read_text(), str(path))
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            targets = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                parent = package.split(".")[:len(package.split(".")) - node.level + 1]
                base = ".".join(parent + ([node.module] if node.module else []))
            targets = [f"{base}.{a.name}" if f"{base}.{a.name}" in modules else base for a in node.names]
        else:
            continue
        for target in targets:
            while target and target not in modules:
                target = target.rpartition(".")[0]
            if target and target != name:
                found.append((target, node.lineno))
    return found


def import_graph(root: Path = ROOT) -> dict[str, dict[str, int]]:
    files = module_files(root)
    return {name: dict(imports_of(name, path, set(files))) for name, path in files.items()}


def cycles(graph: dict[str, dict[str, int]]) -> list[set[str]]:
    """Strongly connected components of more than one module (Tarjan, iterative)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found = []
    for root in graph:
        if root in index:
            continue
        work = [(root, iter(graph[root]))]
        index[root] = low[root] = len(index)
        stack.append(root)
        on_stack.add(root)
        while work:
            node, edges = work[-1]
            for nxt in edges:
                if nxt not in index:
                    index[nxt] = low[nxt] = len(index)
                    stack.append(nxt)
                    on_stack.add(nxt)
                    work.append((nxt, iter(graph[nxt])))
                    break
                if nxt in on_stack:
                    low[node] = min(low[node], index[nxt])
            else:
                work.pop()
                if work:
                    low[work[-1][0]] = min(low[work[-1][0]], low[node])
                if low[node] == index[node]:
                    component = set()
                    while True:
                        member = stack.pop()
                        on_stack.discard(member)
                        component.add(member)
                        if member == node:
                            break
                    if len(component) > 1:
                        found.append(component)
    return found


def upward_arrows(root: Path = ROOT) -> list[str]:
    return [f"{a} -> {b} (line {line})" for a, edges in import_graph(root).items() for b, line in edges.items()
            if LAYERS[b.partition(".")[0]] > LAYERS[a.partition(".")[0]]]


def module_cycles(root: Path = ROOT) -> list[list[str]]:
    """Every circle between modules, each as its sorted module names. The top packages' ``__init__``
    files only point out (test_no_module_imports_its_own_top_package), so they are left out."""
    graph = {a: {b: line for b, line in edges.items() if b not in LAYERS}
             for a, edges in import_graph(root).items() if a not in LAYERS}
    return sorted(sorted(c) for c in cycles(graph))


def test_arrows_between_packages_point_down():
    assert upward_arrows() == []


def test_no_module_imports_its_own_top_package():
    # The top package's __init__ re-exports its modules for users; a module of the package that
    # imports it goes round in a circle through the re-exports.
    inward = [f"{a} -> {b} (line {line})" for a, edges in import_graph().items() for b, line in edges.items()
              if b in LAYERS and a.partition(".")[0] == b and a != b]
    assert inward == []


def outward_from_common(root: Path = ROOT) -> list[str]:
    """Imports from prefdata.common of the project's modules outside it: the bottom layer imports none."""
    return [f"{a} -> {b} (line {line})" for a, edges in import_graph(root).items() if a.startswith("prefdata.common")
            for b, line in edges.items() if not b.startswith("prefdata.common")]


def test_prefdata_common_is_the_bottom_layer():
    assert outward_from_common() == []


RL_USERS = ("prefdata.rl", "prefdata.train_policy")
"""The prefdata modules that may import ``prefdata.rl``: itself and the command that trains the zoo."""


def inward_to_stages(root: Path = ROOT) -> list[str]:
    """Inside a package, a stage that builds on the rest of it is imported by nothing below it:
    online fine-tuning on the offline trainer, reinforcement learning on prefdata's data. Imports of
    ``reward_learning.online`` from the offline reward learning, and of ``prefdata.rl``
    from any prefdata module other than the ones that train a policy."""
    found = []
    for a, edges in import_graph(root).items():
        for b, line in edges.items():
            online = b.startswith("reward_learning.online") and a.startswith("reward_learning") \
                and not a.startswith("reward_learning.online")
            rl = b.startswith("prefdata.rl") and a.startswith("prefdata") and not a.startswith(RL_USERS)
            if online or rl:
                found.append(f"{a} -> {b} (line {line})")
    return found


def test_the_stages_inside_a_package_are_layered_too():
    assert inward_to_stages() == []


def test_no_module_cycles():
    assert module_cycles() == []


def _copy_of_the_source(tmp_path: Path) -> Path:
    for package in LAYERS:
        shutil.copytree(ROOT / package, tmp_path / package, ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
    return tmp_path


def _append(path: Path, text: str) -> None:
    path.write_text(path.read_text() + text)


def test_a_planted_circle_fails_the_check(tmp_path):
    # The checks above, on a copy of the source with one circle planted: losses is imported by the
    # trainer, and now imports it back, at module level.
    root = _copy_of_the_source(tmp_path)
    assert module_cycles(root) == [] and upward_arrows(root) == []
    _append(root / "reward_learning" / "losses.py", "\nfrom reward_learning.trainer import TrainConfig  # noqa\n")
    found = module_cycles(root)
    assert any({"reward_learning.losses", "reward_learning.trainer"} <= set(c) for c in found), found


def test_a_circle_under_type_checking_fails_the_check(tmp_path):
    root = _copy_of_the_source(tmp_path)
    _append(root / "reward_learning" / "methods" / "base.py",
            "\nfrom typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from reward_learning.trainer import Trainer\n")
    found = module_cycles(root)
    assert any({"reward_learning.methods.base", "reward_learning.trainer"} <= set(c) for c in found), found


def test_an_import_out_of_common_fails_the_check(tmp_path):
    root = _copy_of_the_source(tmp_path)
    _append(root / "prefdata" / "common" / "spec.py", "\ndef f():\n    from prefdata.teachers import parse_teacher\n")
    assert any(a.startswith("prefdata.common.spec -> prefdata.teachers") for a in outward_from_common(root))


def test_an_upward_type_only_import_fails_the_check(tmp_path):
    root = _copy_of_the_source(tmp_path)
    _append(root / "prefdata" / "queries.py",
            "\nimport typing\nif typing.TYPE_CHECKING:\n    from reward_learning.model import RewardModel\n")
    assert any(a.startswith("prefdata.queries -> reward_learning.model") for a in upward_arrows(root))


def test_the_checker_sees_function_level_and_relative_imports(tmp_path):
    package = tmp_path / "pkg"
    package.mkdir()
    (package / "__init__.py").write_text("")
    (package / "a.py").write_text("def f():\n    from . import b\n")
    (package / "b.py").write_text("from pkg.a import f\n")
    modules = {"pkg", "pkg.a", "pkg.b"}
    graph = {name: dict(imports_of(name, package / f"{name.rpartition('.')[2]}.py", modules))
             for name in ("pkg.a", "pkg.b")}
    assert graph == {"pkg.a": {"pkg.b": 2}, "pkg.b": {"pkg.a": 1}}
    assert cycles(graph) == [{"pkg.a", "pkg.b"}]


def test_the_architecture_document_lists_every_module():
    text = (ROOT / "docs" / "architecture.md").read_text()
    listed = set(re.findall(r"^- `((?:prefdata|reward_learning|eval|bench)/[\w/]+\.py)`", text, flags=re.M))
    present = {str(p.relative_to(ROOT)) for p in module_files().values()}
    assert sorted(present - listed) == [], "modules missing from docs/architecture.md"
    assert sorted(listed - present) == [], "docs/architecture.md lists modules that do not exist"
