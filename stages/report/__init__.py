"""Range comparison and the night report (paper Sec. 7, Table 2, Figs. 16-18).

Modules: :mod:`.tables` (per object and per frame tables from predictions and detections),
:mod:`.html` (the self-contained HTML report with its plots), :mod:`.stage` (the ``report``
stage).
"""

from .stage import ReportConfig, ReportStage
from .tables import frame_table, object_table, report_json

__all__ = ["ReportConfig", "ReportStage", "frame_table", "object_table", "report_json"]
