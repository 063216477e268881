"""A stage's parameter: a config field with its documentation.

Each stage's Config (a frozen dataclass of such fields) is the one place its parameters are
defined; the algorithms take that Config, so a parameter is never copied into a second class.
"""

from __future__ import annotations

import dataclasses
from typing import Any

__all__ = ["param"]


def param(default: Any, doc: str, **kw: Any) -> Any:
    """A config field with its documentation (shown by ``skyrange stages``)."""
    return dataclasses.field(default=default, metadata={"doc": doc, **kw})
