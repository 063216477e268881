"""A plan as a simulator scenario: its windows become the passes of a simulated night, so a
plan can be closed in a loop (planned, simulated, run through the pipeline, detected)."""

from __future__ import annotations

import dataclasses

import pandas as pd

from pipelines.simulate.scenario import PassSpec, Scenario

__all__ = ["plan_scenario"]

#: the simulator's orbit classes for the predict stage's (real element sets: only for labels)
_SIM_CLASS = {"MEO": "MEO-GPS", "HEO": "HEO-MOLNIYA", "GEO": "GEO", "LEO": "MEO-GPS"}


def plan_scenario(windows: pd.DataFrame, base: Scenario, *, name: str = "plan") -> Scenario:
    """``base`` with the plan's windows as its passes (one per window: region, object, start,
    end; the objects are taken by name from the element-set file given to the simulator) and
    no frames outside them (``margin_s`` 0)."""
    passes = tuple(
        PassSpec(region=r.region, name=r.name, catalog_name=r.name, start_utc=r.start_utc,
                 end_utc=r.end_utc, mid_ra_deg=float("nan"), mid_dec_deg=float("nan"),
                 range_km=float(r.range_left_km), orbit_class=_SIM_CLASS[r[3]])
        for r in windows.itertuples(index=False))
    return dataclasses.replace(base, name=name, passes=passes, margin_s=0.0,
                               description=f"a plan's {len(passes)} windows")
