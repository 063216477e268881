"""Each parameter is defined in one place: its stage's Config (issue 17).

The algorithms take that Config; a second class repeating its fields (the detector's own
parameter class, a matcher's, copied field by field from the stage's) drifts out of step with
nothing to notice. Read from every dataclass of stages/ and algorithms/, and from the source
of every ``param(default, doc)`` call.
"""

from __future__ import annotations

import ast
import dataclasses
import importlib
import inspect
import pkgutil
from pathlib import Path

import algorithms
import stages

ROOT = Path(__file__).resolve().parents[1]
SCALARS = (bool, int, float, str, tuple, type(None))


def dataclasses_of(*packages):
    """Every dataclass defined in a module of ``packages`` (once, where it is defined)."""
    seen = {}
    for pkg in packages:
        for info in pkgutil.walk_packages(pkg.__path__, pkg.__name__ + "."):
            module = importlib.import_module(info.name)
            for _, obj in inspect.getmembers(module, inspect.isclass):
                if dataclasses.is_dataclass(obj) and obj.__module__ == module.__name__:
                    seen[f"{obj.__module__}.{obj.__qualname__}"] = obj
    return seen


def same_default(a, b) -> bool:
    return (a is not dataclasses.MISSING and isinstance(a, SCALARS) and type(a) is type(b)
            and a == b)


def copies(classes: dict) -> list[str]:
    """Documented fields (a Config's parameters) that another dataclass defines again: the
    same name and default, undocumented or with the same doc (two Configs' fields of one name
    and default but their own docs, as catalog's and calibrate's ``min_stars``, are two
    parameters)."""
    out = []
    for cname, cls in classes.items():
        for f in dataclasses.fields(cls):
            if not f.metadata.get("doc"):
                continue
            for oname, other in classes.items():
                if other is cls:
                    continue
                twin = other.__dataclass_fields__.get(f.name)
                if (twin is not None and same_default(f.default, twin.default)
                        and twin.metadata.get("doc", f.metadata["doc"]) == f.metadata["doc"]):
                    out.append(f"{f.name}: {cname} and {oname}")
    return out


def test_no_dataclass_repeats_a_parameter_of_a_config():
    assert copies(dataclasses_of(stages, algorithms)) == []


def test_no_parameter_doc_is_written_twice():
    docs: dict[str, list[str]] = {}
    for pkg in ("stages", "algorithms"):
        for path in sorted((ROOT / pkg).rglob("*.py")):
            for node in ast.walk(ast.parse(path.read_text())):
                if (isinstance(node, ast.Call) and getattr(node.func, "id", None) == "param"
                        and len(node.args) >= 2 and isinstance(node.args[1], ast.Constant)):
                    docs.setdefault(node.args[1].value, []).append(
                        f"{path.relative_to(ROOT)}:{node.lineno}")
    assert {doc: where for doc, where in docs.items() if len(where) > 1} == {}


def test_a_class_copying_a_config_field_by_field_is_found():
    @dataclasses.dataclass(frozen=True)
    class Config:
        eta: float = dataclasses.field(default=0.4, metadata={"doc": "fraction (eq. 16)"})
        mode: str = dataclasses.field(default="stereo", metadata={"doc": "background"})

    @dataclasses.dataclass(frozen=True)
    class Params:  # a hand copy, as DetectParams was of DifferenceConfig
        eta: float = 0.4
        mode: str = "running_average"  # same name, another default: another parameter

    @dataclasses.dataclass(frozen=True)
    class Other:  # same name and default, its own doc: another parameter
        eta: float = dataclasses.field(default=0.4, metadata={"doc": "another fraction"})

    # Params copies a documented eta; Config and Other do not copy each other
    assert copies({"Config": Config, "Params": Params, "Other": Other}) == [
        "eta: Config and Params", "eta: Other and Params"]
