"""The import rule of the project's layers, read from every module's source (ast).

pipelines -> stages -> algorithms -> geometry, schemas: a layer imports only itself and the
layers below it; geometry and schemas import nothing else of the project; no stage package
imports another (what two stages share lives in algorithms/, or in a private module of
stages/ such as stages/_frames.py); dask is used only by pipelines/executors.py.
"""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("pipelines", "stages", "algorithms", "geometry", "schemas")
#: what each layer may import of the project
ALLOWED = {
    "pipelines": set(PACKAGES),
    "stages": {"stages", "algorithms", "geometry", "schemas"},
    "algorithms": {"algorithms", "geometry", "schemas"},
    "geometry": {"geometry"},
    "schemas": {"schemas"},
}
#: modules of stages/ that are no stage: the framework and the helpers stages share
SHARED_STAGE_MODULES = {"__init__", "base"}


def module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def imported_modules(source: str, module: str, is_package: bool) -> set[str]:
    """Every module ``module`` imports, anywhere in it (function-level imports too), with
    relative imports resolved."""
    package = module if is_package else module.rpartition(".")[0]
    out = set()
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            out.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[:len(base) - (node.level - 1)]
                name = ".".join(base + ([node.module] if node.module else []))
            else:
                name = node.module
            out.add(name)
            # `from pkg import sub` may import a submodule
            out.update(f"{name}.{alias.name}" for alias in node.names)
    return out


def project_modules():
    """(module name, path, the project modules and third-party packages it imports)."""
    for pkg in PACKAGES:
        for path in sorted((ROOT / pkg).rglob("*.py")):
            name = module_name(path)
            yield name, path, imported_modules(path.read_text(), name,
                                               path.name == "__init__.py")


def stage_of(module: str) -> str | None:
    """The stage package (or single-module stage) a module of stages/ belongs to; None for
    the framework and the shared private modules."""
    parts = module.split(".")
    if parts[0] != "stages" or len(parts) < 2:
        return None
    top = parts[1]
    return None if top in SHARED_STAGE_MODULES or top.startswith("_") else top


def test_each_layer_imports_only_itself_and_the_layers_below():
    wrong = []
    for name, path, imports in project_modules():
        layer = name.split(".")[0]
        for imp in imports:
            top = imp.split(".")[0]
            if top in PACKAGES and top not in ALLOWED[layer]:
                wrong.append(f"{path.relative_to(ROOT)} imports {imp}")
    assert wrong == []


def test_geometry_and_schemas_import_nothing_else_of_the_project():
    wrong = [f"{path.relative_to(ROOT)} imports {imp}"
             for name, path, imports in project_modules()
             if name.split(".")[0] in ("geometry", "schemas")
             for imp in imports
             if imp.split(".")[0] in PACKAGES and imp.split(".")[0] != name.split(".")[0]]
    assert wrong == []


def test_no_stage_package_imports_another_stage():
    wrong = []
    for name, path, imports in project_modules():
        if not name.startswith("stages."):
            continue
        mine = stage_of(name)
        for imp in imports:
            other = stage_of(imp)
            if other is not None and other != mine:
                wrong.append(f"{path.relative_to(ROOT)} imports {imp}")
    assert wrong == []


def test_dask_is_imported_only_by_the_executors():
    wrong = [f"{path.relative_to(ROOT)} imports {imp}"
             for name, path, imports in project_modules()
             if name != "pipelines.executors"
             for imp in imports if imp.split(".")[0] in ("dask", "distributed")]
    assert wrong == []


def test_the_import_reader_resolves_relative_and_function_level_imports():
    source = ("from ..difference.stage import X\n"
              "def f():\n"
              "    from distributed import Client\n"
              "    import stages.starmatch\n")
    got = imported_modules(source, "stages.rematch.stage", is_package=False)
    assert {"stages.difference.stage", "distributed", "stages.starmatch"} <= got
    assert stage_of("stages.difference.stage") == "difference"
    assert stage_of("stages._frames") is None and stage_of("stages.base") is None
