"""Planning a night (issue 20): which fields, when, for which objects, so that both stations
catch them sunlit in a dark sky.

Modules: :mod:`.targets` (which element sets), :mod:`.tracks` (propagation and the conditions
at both stations), :mod:`.windows` (fields and in-field windows), :mod:`.schedule` (the
visits: three greedy strategies, the best kept), :mod:`.survey` (fields fixed on the Earth,
visited in turn), :mod:`.night` (a plan of the night, its regions and schedule),
:mod:`.chart` (the sky chart), :mod:`.record` (into night.toml and ``<night>/plan/``). The
Sun, Moon and shadow are in :mod:`geometry.illumination`.
"""

from .chart import sky_chart_png
from .night import (
    WINDOW_COLUMNS,
    NightPlan,
    brightness_class,
    night_span,
    plan_night,
    plan_survey,
    star_counter,
)
from .record import apply_plan, describe_changes
from .schedule import STRATEGIES, Schedule, Visit, best_schedule, catches, slew_time_s
from .targets import select_targets
from .tracks import Conditions, Tracks, compute_tracks, magnitude_estimate
from .windows import Candidate, candidate_windows, field_mask, windows_in_field

__all__ = ["STRATEGIES", "WINDOW_COLUMNS", "Candidate", "Conditions", "NightPlan", "Schedule",
           "Tracks", "Visit", "apply_plan", "best_schedule", "brightness_class",
           "candidate_windows", "catches", "compute_tracks", "describe_changes", "field_mask",
           "magnitude_estimate", "night_span", "plan_night", "plan_survey", "select_targets",
           "sky_chart_png", "slew_time_s", "star_counter", "windows_in_field"]
