"""Benchmark: 2-degree box queries (mag 9-12) on a 10-million-star local catalog.

Not collected by pytest (the name does not start with ``test_``); run it as

    python tests/bench_catalog.py [--rows N] [--seed S] [--repeat K] [--keep DIR]

It builds a seeded synthetic all-sky catalog in a temporary folder (uniform on the sphere,
magnitudes rising in number towards 16, proper motions with 10 % missing), writes it with
:func:`algorithms.catalog.write_catalog`, and times :meth:`LocalCatalog.query_box` at several
field centres, including one across RA 0/360 and one at Dec +80. For each it prints the first
and the median time, the row groups read out of the total, the rows read and the stars found.
Target: under 0.5 s per query. Exit status 1 if a query misses it.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

TARGET_S = 0.5
BOX_DEG = 2.0
MAG_RANGE = (9.0, 12.0)
EPOCH = 2012.809  # the paper's night
FIELDS = [  # (ra_deg, dec_deg, label)
    (0.4, 10.0, "across RA 0/360"),
    (180.0, 0.0, "equator"),
    (45.0, 80.0, "dec +80"),
    (300.0, -45.0, "south"),
    (17.0, 30.5, "paper field (Table 1)"),
    (123.0, 89.5, "at the pole"),
]


def synthetic_table(rows: int, seed: int):
    """A seeded all-sky catalog as a pyarrow Table."""
    import numpy as np
    import pyarrow as pa

    rng = np.random.default_rng(seed)
    pm_ra = rng.normal(0.0, 15.0, rows).astype(np.float32)
    pm_dec = rng.normal(0.0, 15.0, rows).astype(np.float32)
    missing = rng.random(rows) < 0.1
    pm_ra[missing] = np.nan
    pm_dec[missing] = np.nan
    return pa.table({
        "star_id": rng.permutation(rows).astype(np.int64),
        "ra_deg": rng.uniform(0.0, 360.0, rows),
        "dec_deg": np.degrees(np.arcsin(rng.uniform(-1.0, 1.0, rows))),
        "mag": np.clip(16.0 - rng.exponential(1.5, rows), 1.0, 16.0).astype(np.float32),
        "pm_ra_cosdec_mas_yr": pm_ra,
        "pm_dec_mas_yr": pm_dec,
        "epoch_jyear": np.full(rows, 2000.0),
        "catalog": pa.DictionaryArray.from_arrays(np.zeros(rows, dtype=np.int32),
                                                  ["synthetic"]),
    })


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rows", type=int, default=10_000_000)
    parser.add_argument("--seed", type=int, default=20121022)
    parser.add_argument("--repeat", type=int, default=5, help="timed repeats per field")
    parser.add_argument("--keep", type=Path, help="write the catalog here and keep it")
    args = parser.parse_args(argv)

    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    from algorithms.catalog import LocalCatalog, write_catalog

    with tempfile.TemporaryDirectory(prefix="skyrange-bench-") as tmp:
        path = (args.keep or Path(tmp)) / "bench_catalog.parquet"
        t0 = time.perf_counter()
        table = synthetic_table(args.rows, args.seed)
        t1 = time.perf_counter()
        write_catalog(table, path)
        t2 = time.perf_counter()
        del table
        with LocalCatalog(path) as cat:
            t3 = time.perf_counter()
            print(f"catalog: {cat.num_rows:,} rows, {cat.num_row_groups:,} row groups, "
                  f"{path.stat().st_size / 2**20:,.0f} MiB; generated in {t1 - t0:.1f} s, "
                  f"written in {t2 - t1:.1f} s, opened in {t3 - t2:.2f} s")
            print(f"query: {BOX_DEG:g} x {BOX_DEG:g} deg box, mag {MAG_RANGE[0]:g}-"
                  f"{MAG_RANGE[1]:g}, epoch {EPOCH} (page cache warm)")
            header = (f"{'field':24s} {'ra':>6s} {'dec':>6s} {'first s':>8s} {'median s':>9s} "
                      f"{'groups read':>12s} {'rows read':>10s} {'stars':>6s}")
            print(header)
            worst = 0.0
            for ra, dec, label in FIELDS:
                times = []
                for _ in range(args.repeat + 1):
                    start = time.perf_counter()
                    df = cat.query_box(ra, dec, BOX_DEG, BOX_DEG, mag_min=MAG_RANGE[0],
                                       mag_max=MAG_RANGE[1], epoch_jyear=EPOCH)
                    times.append(time.perf_counter() - start)
                groups = df.attrs["row_groups"]
                rows_read = int(cat.row_group_stats["num_rows"].iloc[list(groups)].sum())
                median = statistics.median(times[1:])
                worst = max(worst, times[0], median)
                print(f"{label:24s} {ra:6.1f} {dec:6.1f} {times[0]:8.4f} {median:9.4f} "
                      f"{len(groups):5d} / {cat.num_row_groups:<5d} {rows_read:10,d} "
                      f"{len(df):6d}")
    verdict = "OK" if worst < TARGET_S else "SLOW"
    print(f"slowest query {worst:.4f} s (target < {TARGET_S} s): {verdict}")
    return 0 if worst < TARGET_S else 1


if __name__ == "__main__":
    sys.exit(main())
