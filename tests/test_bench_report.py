"""``skyrange bench``'s table: each figure beside its target and its ratio to the recorded
figure of the same night (pipelines.bench_report)."""

from __future__ import annotations

import json

from pipelines.bench import TARGETS
from pipelines.bench_report import comparable, format_bench, read_reference, record_reference


def _figures(e2e=0.09, rate1=11.0, rate2=20.0, hw=0.93):
    return {
        "scenario": "paper", "seed": 11, "pairs": 231,
        "stages": {"calibrate": {"median_s": 0.02, "per": "frame"},
                   "difference": {"median_s": 0.03, "per": "pair"}},
        "end_to_end_s_per_pair": e2e, "pairs_per_s": {"1": rate1, "2": rate2},
        "seconds": {"1": 231 / rate1, "2": 231 / rate2}, "all_seconds": {},
        "cluster_start_s": {"1": 0.0, "2": 2.5},
        "night_minutes": {"1": 1350 / rate1 / 60, "2": 1350 / rate2 / 60},
        "scaling_efficiency": rate2 / (2 * rate1), "scaling_efficiency_best": None,
        "hardware_efficiency": hw, "hardware_pairs_per_s": hw * 2 * rate1,
        "hardware_seconds": [[20.1, 20.4]], "peak_rss_mib": 370.0, "targets": TARGETS,
    }


def test_each_figure_is_printed_with_its_ratio_to_the_recorded_one(tmp_path):
    ref = _figures(e2e=0.12)
    text = format_bench(_figures(e2e=0.09), ref)
    assert "end to end: 0.090 s per pair per core" in text and "x0.75 of last" in text


def test_a_figure_past_its_target_is_marked():
    text = format_bench(_figures(e2e=0.14))
    assert "MISS end to end" in text and "ok   peak memory" in text


def test_scaling_below_90_percent_passes_within_5_points_of_the_hardware():
    ok = format_bench(_figures(rate2=19.0, hw=0.88))  # 86 % against the hardware's 88 %
    miss = format_bench(_figures(rate2=17.0, hw=0.88))  # 77 %
    assert "ok   scaling efficiency: 86%" in ok and "reaches 98% of that" in ok
    assert "MISS scaling efficiency: 77%" in miss


def test_figures_of_another_night_are_not_compared():
    other = dict(_figures(), pairs=100)
    assert not comparable(_figures(), other)
    assert "no recorded figures of this night" in format_bench(_figures(), other)


def test_recorded_figures_read_back_as_the_reference(tmp_path):
    path = record_reference(_figures(), tmp_path / "bench" / "figures.json")
    ref = read_reference(path)
    assert comparable(_figures(), ref) and ref["end_to_end_s_per_pair"] == 0.09
    assert json.loads(path.read_text())["stages"]["calibrate"] == {"median_s": 0.02,
                                                                   "per": "frame"}


def test_a_missing_or_broken_reference_is_none(tmp_path):
    assert read_reference(tmp_path / "absent.json") is None
    (tmp_path / "bad.json").write_text("{not json")
    assert read_reference(tmp_path / "bad.json") is None
