"""One retry of each pair with too many candidates: cold star re-match, re-differencing
(paper Sec. 5, last paragraph): the ``rematch`` stage and the night's final tables."""

from .stage import RETRY_RUN_ID, RematchConfig, RematchStage

__all__ = ["RETRY_RUN_ID", "RematchConfig", "RematchStage"]
