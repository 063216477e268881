"""The plan's section of the night report: what ``skyrange plan`` planned for the night (its
windows table and sky chart, ``<night>/plan/``), shown when the night was planned so."""

from __future__ import annotations

import base64
import html

import pandas as pd

from .html import table_html

__all__ = ["with_plan"]

_SHOWN = ["visit", "name", "class", "region", "start_utc", "end_utc", "elevation_left_deg",
          "elevation_right_deg", "sunlit", "range_left_km", "magnitude", "brightness"]


def with_plan(page: str, windows: pd.DataFrame | None, chart_png: bytes | None) -> str:
    """``page`` with a "Plan of the night" section before its end; unchanged without a plan."""
    if windows is None and chart_png is None:
        return page
    parts = ["<h2>Plan of the night (skyrange plan)</h2>"]
    if windows is not None:
        n_obj, n_vis = windows.object_id.nunique(), windows.visit.nunique()
        parts.append(f"<p>{n_obj} object{'s' * (n_obj != 1)} planned in {n_vis} "
                     f"visit{'s' * (n_vis != 1)}.</p>")
        parts.append(table_html(windows[_SHOWN]))
    if chart_png is not None:
        src = "data:image/png;base64," + base64.b64encode(chart_png).decode("ascii")
        parts.append(f"<div><img alt='{html.escape('sky chart of the plan')}' src='{src}'>"
                     "</div>")
    end = page.rindex("</body>")
    return page[:end] + "\n".join(parts) + "\n" + page[end:]
