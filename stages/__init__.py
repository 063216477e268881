"""The stages of a night. Importing this package registers every product stage.

Each stage lives in its own module or subpackage of ``stages`` (pure computations plus a thin
:class:`stages.base.Stage` wrapper decorated with :func:`stages.base.register_stage`); they are
found here by discovery, so adding a stage touches no shared file.
"""

import importlib
import pkgutil

from .base import STAGES, Connection, Stage, StageIO, param, register_stage

__all__ = ["STAGES", "Connection", "Stage", "StageIO", "param", "register_stage"]

for _info in sorted(pkgutil.iter_modules(__path__), key=lambda m: m.name):
    if _info.name != "base" and not _info.name.startswith("_"):
        importlib.import_module(f"{__name__}.{_info.name}")
