"""A toy stage that lives in the tests: it exercises the framework end to end."""

from __future__ import annotations

from dataclasses import dataclass

import pandas as pd
import pyarrow as pa

from schemas import ArtifactType, register
from stages.base import Connection, Stage, param

TOY_LINES = register(ArtifactType(
    "toy_lines", "parquet", ("night",), "{night}/toy/lines.parquet",
    "each line of the TLE file with its length times a factor",
    schema=pa.schema([("line_no", pa.int64()), ("text", pa.string()),
                      ("weight", pa.float64())]),
    sort_by=("line_no",)))


@dataclass(frozen=True)
class ToyConfig:
    factor: float = param(2.0, "multiplies each line length")
    label: str = param("toy", "a free-text label")


class ToyStage(Stage):
    """Counts the characters of each line of the night's TLE file."""

    name = "toy"
    version = "1"
    inputs = {"tle": Connection("tle", "the element sets, as text", prerequisite=True)}
    outputs = {"lines": Connection("toy_lines", "one row per line")}
    Config = ToyConfig
    calls = 0

    def run_night(self, io):
        type(self).calls += 1
        text = io.read_one("tle")
        lines = text.splitlines()
        io.write("lines", pd.DataFrame({
            "line_no": range(len(lines)), "text": lines,
            "weight": [len(x) * self.config.factor for x in lines]}))


@dataclass(frozen=True)
class PartConfig:
    factor: float = param(2.0, "multiplies each line length")
    fail_on: str = param("", "a unit that raises (to test resuming)")
    sleep_s: float = param(0.0, "time each unit takes (to test killing)")


class PartitionedToyStage(Stage):
    """The toy stage split into one unit per line of the TLE file."""

    name = "toy-parts"
    version = "1"
    inputs = {"tle": Connection("tle", "the element sets, as text", prerequisite=True)}
    outputs = {"lines": Connection("toy_lines", "one row per line")}
    Config = PartConfig
    calls: list[str] = []

    def units(self, io):
        return [f"line-{i:03d}" for i in range(len(io.read_one("tle").splitlines()))]

    def run_unit(self, io, unit):
        import time

        type(self).calls.append(unit)
        if unit == self.config.fail_on:
            raise RuntimeError(f"unit {unit} fails")
        time.sleep(self.config.sleep_s)
        i = int(unit.split("-")[1])
        line = io.read_one("tle").splitlines()[i]
        return {"lines": pd.DataFrame({"line_no": [i], "text": [line],
                                       "weight": [len(line) * self.config.factor]})}
