"""``signals.parquet``'s Arrow tables built from the columns' arrays (``ingest.signal_sink``)
against ``pa.Table.from_pandas``: the same table, and the same Parquet bytes, on signals with
missing SPNs, unused and missing categories."""

import io

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
from torsion.ingest.signal_sink import _arrow_table, signals_schema


def _signals(n: int, seed: int) -> pd.DataFrame:
    rng = np.random.default_rng(seed)
    spn = rng.integers(80, 2000, n)
    codes = rng.integers(-1, 3, n)  # -1: a missing text
    return pd.DataFrame(
        {
            "time_s": np.sort(rng.random(n)),
            "pgn": rng.integers(0, 65536, n),
            "spn": pd.arrays.IntegerArray(spn, rng.random(n) < 0.2),
            "signal": pd.Categorical.from_codes(codes, categories=["A", "B", "C", "unused"]),
            "role": pd.Categorical.from_codes(np.zeros(n, dtype=np.int8), categories=["", "pedal"]),
            "value": np.where(rng.random(n) < 0.1, np.nan, rng.normal(size=n)),
            "unit": pd.Categorical(rng.choice(["", "%", "rpm"], n)),
            "source_address": rng.integers(0, 256, n),
        }
    )


def _parquet(table: pa.Table, schema) -> bytes:
    out = io.BytesIO()
    with pq.ParquetWriter(out, schema) as writer:
        writer.write_table(table)
    return out.getvalue()


def test_the_same_table_and_parquet_bytes_as_from_pandas():
    schema = signals_schema()
    for n, seed in ((1, 1), (7, 2), (5000, 3)):
        signals = _signals(n, seed)
        ours = _arrow_table(signals, "logs/a.mcap", schema)
        file_column = pd.Categorical.from_codes(np.zeros(n, dtype=np.int32), ["logs/a.mcap"])
        theirs = pa.Table.from_pandas(
            signals.assign(file=file_column), schema=schema, preserve_index=False
        )
        assert ours.equals(theirs)  # (the writer's schema carries the pandas metadata)
        for name in ("spn", "signal", "value"):  # missing values: null both ways
            assert ours.column(name).null_count == theirs.column(name).null_count
            assert ours.column(name).null_count > 0 or n < 10
        assert _parquet(ours, schema) == _parquet(theirs, schema)
