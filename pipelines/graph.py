"""The stage graph: which stage makes each artifact, which stages a stage reads from, and an
order in which every stage runs after those whose outputs it reads."""

from __future__ import annotations

from collections.abc import Iterable

from schemas.errors import ContractError
from stages.base import STAGES, Stage

__all__ = ["producers", "stage_dependencies", "stage_order"]


def producers(stages: Iterable[type[Stage]] | None = None) -> dict[str, str]:
    """The stage among ``stages`` (default: every registered stage) that makes each artifact:
    artifact name -> stage name."""
    out = {}
    for cls in (stages if stages is not None else STAGES.values()):
        for conn in cls.outputs.values():
            out[conn.artifact] = cls.name
    return out


def stage_dependencies(stages: Iterable[type[Stage]] | None = None) -> dict[str, list[str]]:
    """For each stage, the stages among ``stages`` whose outputs it reads (optional inputs
    too: a stage that reads an output when present must run after its producer)."""
    pool = {cls.name: cls for cls in (stages if stages is not None else STAGES.values())}
    produced = producers(pool.values())
    return {name: sorted({produced[c.artifact] for c in cls.inputs.values()
                          if c.artifact in produced and produced[c.artifact] != name})
            for name, cls in pool.items()}


def stage_order(stages: Iterable[type[Stage]] | None = None) -> list[type[Stage]]:
    """Stages sorted so that each runs after the stages whose outputs it reads."""
    pool = {cls.name: cls for cls in (stages if stages is not None else STAGES.values())}
    deps = stage_dependencies(pool.values())
    order, done, visiting = [], set(), set()

    def visit(name: str) -> None:
        if name in done:
            return
        if name in visiting:
            raise ContractError(f"stages form a cycle through {name!r}")
        visiting.add(name)
        for dep in deps[name]:
            visit(dep)
        visiting.discard(name)
        done.add(name)
        order.append(pool[name])

    for name in sorted(pool):
        visit(name)
    return order
