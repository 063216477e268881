"""The stages of a night. Importing this package registers every product stage.

Each stage module holds pure computations and a thin :class:`stages.base.Stage` wrapper.
"""

from .base import STAGES, Connection, Stage, StageIO, param, register_stage

__all__ = ["STAGES", "Connection", "Stage", "StageIO", "param", "register_stage"]
