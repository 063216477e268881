"""Every artifact type round-trips, and every validation error names artifact, file and column."""

from __future__ import annotations

import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from schemas import (
    ARTIFACTS,
    ArtifactType,
    ContractError,
    SchemaError,
    read_artifact,
    read_table,
    write_artifact,
    write_table,
)


def sample_table(schema: pa.Schema, rows: int = 3) -> pa.Table:
    """Rows of plausible values for any schema of the contract."""
    cols = {}
    for f in schema:
        t = f.type
        if pa.types.is_timestamp(t):
            v = pd.date_range("2012-10-22T22:00:00", periods=rows, freq="8s", tz="UTC")
            cols[f.name] = pa.array(v, type=t)
        elif pa.types.is_floating(t):
            cols[f.name] = pa.array([1.5 * (i + 1) for i in range(rows)], type=t)
        elif pa.types.is_integer(t):
            cols[f.name] = pa.array(list(range(rows, 0, -1)), type=t)
        elif pa.types.is_list(t):  # e.g. orbits.covariance, 36 values a row
            cols[f.name] = pa.array([[0.5 * (i + 1)] * 36 for i in range(rows)], type=t)
        elif pa.types.is_boolean(t):
            cols[f.name] = pa.array([i % 2 == 0 for i in range(rows)], type=t)
        else:
            cols[f.name] = pa.array([f"{f.name}-{rows - i}" for i in range(rows)], type=t)
    return pa.table(cols, schema=schema)


TABLES = sorted(n for n, a in ARTIFACTS.items() if a.storage == "parquet")


def test_every_artifact_type_has_a_template_within_the_night():
    for art in ARTIFACTS.values():
        assert art.template.startswith("{night}/"), art.name


@pytest.mark.parametrize("name", TABLES)
def test_table_artifact_round_trips(tmp_path, name):
    art = ARTIFACTS[name]
    table = sample_table(art.schema)
    path = write_artifact(name, table, tmp_path / "t.parquet")
    back = read_artifact(name, path)
    expected = table.sort_by([(c, "ascending") for c in art.sort_by]) if art.sort_by else table
    assert back.equals(expected)


@pytest.mark.parametrize("name", TABLES)
def test_table_write_is_byte_identical_on_rerun(tmp_path, name):
    table = sample_table(ARTIFACTS[name].schema)
    a = write_table(name, table, tmp_path / "a.parquet").read_bytes()
    b = write_table(name, table.to_pandas(), tmp_path / "b.parquet").read_bytes()
    assert a == b


def test_writer_sorts_rows_by_the_declared_key(tmp_path):
    table = sample_table(ARTIFACTS["pairs"].schema)
    back = read_table("pairs", write_table("pairs", table, tmp_path / "p.parquet"))
    assert back.column("pair_id").to_pylist() == ["pair_id-1", "pair_id-2", "pair_id-3"]


def test_writer_refuses_missing_column_naming_artifact_file_and_column(tmp_path):
    table = sample_table(ARTIFACTS["detections"].schema).drop_columns(["range_left_km"])
    path = tmp_path / "d.parquet"
    with pytest.raises(SchemaError, match=r"detections: .*d\.parquet: missing column "
                                          r"'range_left_km'"):
        write_table("detections", table, path)
    assert not path.exists()


def test_writer_refuses_a_value_of_the_wrong_type(tmp_path):
    df = sample_table(ARTIFACTS["pairs"].schema).to_pandas()
    df["dt_s"] = ["fast", "slow", "never"]
    with pytest.raises(SchemaError, match=r"pairs: .*column 'dt_s' cannot be stored as double"):
        write_table("pairs", df, tmp_path / "p.parquet")


def test_writer_refuses_nulls_in_a_required_column(tmp_path):
    df = sample_table(ARTIFACTS["pairs"].schema).to_pandas()
    df.loc[1, "pair_id"] = None
    with pytest.raises(SchemaError, match="column 'pair_id' has 1 nulls"):
        write_table("pairs", df, tmp_path / "p.parquet")


def test_writer_refuses_unexpected_column(tmp_path):
    df = sample_table(ARTIFACTS["pairs"].schema).to_pandas()
    df["colour"] = "red"
    with pytest.raises(SchemaError, match="unexpected column 'colour'"):
        write_table("pairs", df, tmp_path / "p.parquet")


def test_reader_refuses_missing_column_naming_artifact_file_and_column(tmp_path):
    table = sample_table(ARTIFACTS["pairs"].schema).drop_columns(["t_mid"])
    path = tmp_path / "p.parquet"
    pq.write_table(table, path)
    with pytest.raises(SchemaError, match=r"pairs: .*p\.parquet: missing column 't_mid'"):
        read_table("pairs", path)


def test_reader_refuses_a_column_of_the_wrong_type(tmp_path):
    table = sample_table(ARTIFACTS["pairs"].schema)
    table = table.set_column(table.schema.get_field_index("dt_s"), "dt_s",
                             pa.array(["a", "b", "c"]))
    path = tmp_path / "p.parquet"
    pq.write_table(table, path)
    with pytest.raises(SchemaError, match="column 'dt_s' has type string, expected double"):
        read_table("pairs", path)


def test_reader_refuses_a_file_that_is_not_parquet(tmp_path):
    path = tmp_path / "p.parquet"
    path.write_bytes(b"not parquet at all")
    with pytest.raises(SchemaError, match=r"pairs: .*not a readable Parquet file"):
        read_table("pairs", path)


def test_reader_reports_a_missing_file(tmp_path):
    with pytest.raises(SchemaError, match="file not found"):
        read_table("pairs", tmp_path / "nope.parquet")


def test_interrupted_table_write_keeps_old_file(tmp_path, monkeypatch):
    path = tmp_path / "p.parquet"
    table = sample_table(ARTIFACTS["pairs"].schema)
    write_table("pairs", table, path)
    before = path.read_bytes()

    def boom(*a, **k):
        raise OSError("disk vanished mid-write")

    monkeypatch.setattr(pq, "write_table", boom)
    with pytest.raises(OSError, match="disk vanished"):
        write_table("pairs", table.slice(0, 1), path)
    assert path.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["p.parquet"]


def test_manifest_artifact_round_trips(tmp_path, manifest):
    path = write_artifact("night_manifest", manifest, tmp_path / "night.toml")
    assert read_artifact("night_manifest", path) == manifest


def test_text_artifact_round_trips(tmp_path):
    text = "ISS\n1 25544U ...\n2 25544 ...\n"
    assert read_artifact("tle", write_artifact("tle", text, tmp_path / "t.txt")) == text


def test_fits_artifact_round_trips(tmp_path, small_image, frame_header):
    path = write_artifact("raw_frame", (small_image, frame_header), tmp_path / "f.fits")
    image, header = read_artifact("raw_frame", path)
    assert (image == small_image).all()
    assert header == frame_header


def test_declaration_with_template_not_matching_dimensions_fails_early():
    with pytest.raises(ContractError, match="template"):
        ArtifactType("bad", "text", ("night", "station"), "{night}/x.txt", "doc")


def test_parquet_declaration_without_schema_fails_early():
    with pytest.raises(ContractError, match="needs a schema"):
        ArtifactType("bad", "parquet", ("night",), "{night}/x.parquet", "doc")
