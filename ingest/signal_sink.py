"""Where a streamed file's decoded signals go: Parquet part files, its run-detection rows, the
speed ranges, and ``signals.parquet`` joined from the parts (:func:`join_parts`).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .spill import RUN_SPNS, RunRows, Series

SLICE_ROWS = 65_536  # smallest Parquet row group written
RANGE_ROLES = (("engine_speed", "rpm"), ("vehicle_speed", "km/h"), ("pedal", "%"))


def signals_schema():
    import pandas as pd
    import pyarrow as pa

    text = pa.dictionary(pa.int32(), pa.string())
    template = pd.DataFrame(
        {
            "time_s": pd.Series([0.0]),
            "pgn": pd.Series([0], dtype="int64"),
            "spn": pd.array([1], dtype="Int64"),
            "signal": pd.Categorical(["a"]),
            "role": pd.Categorical(["a"]),
            "value": pd.Series([0.0]),
            "unit": pd.Categorical(["a"]),
            "source_address": pd.Series([0], dtype="int64"),
            "file": pd.Categorical(["a"]),
        }
    )
    fields = [
        ("time_s", pa.float64()),
        ("pgn", pa.int64()),
        ("spn", pa.int64()),
        ("signal", text),
        ("role", text),
        ("value", pa.float64()),
        ("unit", text),
        ("source_address", pa.int64()),
        ("file", text),
    ]
    metadata = pa.Schema.from_pandas(template, preserve_index=False).metadata
    return pa.schema(fields).with_metadata(metadata)


def _arrow_table(signals, file: str, schema):
    """The Arrow table of a signals table (:data:`ingest.j1939.SIGNAL_COLUMNS`, the text columns
    categorical) and its ``file`` column, in ``schema``: what ``pa.Table.from_pandas`` makes of
    it, built from the columns' arrays (a categorical's codes and categories as a dictionary
    array, the nullable SPN with its mask, a float's NaN as null) in a third of its time (issue
    29)."""
    import pandas as pd
    import pyarrow as pa

    def text(codes: np.ndarray, categories) -> pa.DictionaryArray:
        codes = np.asarray(codes, dtype=np.int32)
        words = pa.array(list(categories), type=pa.string())
        nulls = codes < 0
        indices = pa.array(codes, mask=nulls) if nulls.any() else pa.array(codes)
        return pa.DictionaryArray.from_arrays(indices, words)

    arrays = []
    for field in schema:
        if field.name == "file":
            arrays.append(text(np.zeros(len(signals), dtype=np.int32), [file]))
            continue
        column = signals[field.name]
        if isinstance(column.dtype, pd.CategoricalDtype):
            arrays.append(text(column.cat.codes.to_numpy(), column.cat.categories))
        elif isinstance(column.dtype, pd.Int64Dtype):
            missing = column.isna().to_numpy()
            values = column.to_numpy(dtype=np.int64, na_value=0)
            arrays.append(
                pa.array(values, type=field.type, mask=missing if missing.any() else None)
            )
        else:
            # NaN as null, as from_pandas takes a float column
            arrays.append(pa.array(column.to_numpy(), type=field.type, from_pandas=True))
    return pa.Table.from_arrays(arrays, schema=schema)


class RunSignals:
    """The run-detection rows of one streamed file, as ``ingest.runs`` reads them
    (``samples.series`` / ``samples.spn_series``): ``series(spn)`` gives the ``samples.Samples``
    (or the spilled reader) of the source address the SPN is read from."""

    def __init__(self, chosen: dict[int, tuple[int, Series]]) -> None:
        self._chosen = chosen

    def series(self, spn: int):
        from .samples import Samples

        found = self._chosen.get(spn)
        if found is None:
            return Samples(np.empty(0), np.empty(0))
        return found[1].samples()

    def __len__(self) -> int:
        return sum(self.series(spn).__len__() for spn in self._chosen)

    def __getitem__(self, column: str):
        """A column of :meth:`to_frame` (the table ``run_signals`` returned before the spill)."""
        return self.to_frame()[column]

    def to_frame(self):
        """Every kept row as a table ``time_s, spn, value, source_address`` (for inspection and
        tests: it reads the spilled series back into memory)."""
        import pandas as pd

        pieces = []
        for spn, (address, _) in self._chosen.items():
            t, v = self.series(spn).arrays()
            pieces.append(
                pd.DataFrame({"time_s": t, "spn": spn, "value": v, "source_address": address})
            )
        return pd.concat(pieces, ignore_index=True) if pieces else pd.DataFrame()

    def remove(self) -> None:
        for _, series in self._chosen.values():
            if series.spill is not None:
                series.spill.remove()
        self._chosen = {}


class SignalSink:
    """One file's decoded signals, chunk by chunk: appended to a Parquet part file (a hidden
    temporary next to ``signals.parquet``, joined into it at the end), the rows run detection
    needs kept (:class:`RunRows`: in memory, the speeds and the pedal spilled to temporaries of
    the folder), and the value ranges of the summary."""

    def __init__(self, out_dir: Path, file: str, schema) -> None:
        self.out_dir, self.file, self.schema = out_dir, file, schema
        self.part: Path | None = None
        self.writer = None
        self.rows = 0
        self.largest_chunk_bytes = 0  # frames + signals of the largest chunk, in memory
        self.chunks = 1
        # the speeds and the pedal spilled to temporaries of out_dir (see SPILLED_SPNS)
        self._run_rows = RunRows(spill_to=out_dir)
        self._signals: RunSignals | None = None
        self._ranges: dict[str, list[float]] = {}

    def add(self, signals) -> None:
        import pandas as pd
        import pyarrow.parquet as pq

        if len(signals) == 0:
            return
        self.rows += len(signals)
        self.largest_chunk_bytes = max(
            self.largest_chunk_bytes, int(signals.memory_usage(deep=True).sum())
        )
        for role, unit in RANGE_ROLES:
            values = signals["value"].to_numpy()[(signals["role"] == role).to_numpy()]
            values = values[~np.isnan(values)]
            if len(values):
                key = f"{role} [{unit}]"
                low, high = float(values.min()), float(values.max())
                old = self._ranges.get(key)
                self._ranges[key] = (
                    [low, high]
                    if old is None
                    else [
                        min(old[0], low),
                        max(old[1], high),
                    ]
                )
        spn = signals["spn"].to_numpy(dtype=np.int64, na_value=-1)
        value = signals["value"].to_numpy()
        keep = np.isin(spn, RUN_SPNS) & ~np.isnan(value)
        self._run_rows.add(
            signals["time_s"].to_numpy()[keep],
            spn[keep],
            value[keep],
            signals["source_address"].to_numpy()[keep],
        )
        for column in ("signal", "role", "unit"):
            if not isinstance(signals[column].dtype, pd.CategoricalDtype):
                signals[column] = signals[column].astype(str).astype("category")
        if self.writer is None:
            from torsion.fileio import temp_name, will_write

            # a temporary of signals.parquet: a crashed ingest's part is removed by the next
            will_write(self.out_dir / "signals.parquet")
            self.part = temp_name(self.out_dir / "signals.parquet")
            self.writer = pq.ParquetWriter(str(self.part), self.schema)
        # converted and written a quarter at a time: Arrow's copy stays a fraction of a chunk
        step = max(SLICE_ROWS, -(-len(signals) // 4))
        for first in range(0, len(signals), step):
            table = _arrow_table(signals.iloc[first : first + step], self.file, self.schema)
            self.writer.write_table(table)
            del table

    def run_signals(self) -> RunSignals:
        """What ingest.runs reads of :data:`RUN_SPNS` (see there): per SPN the series of the
        source address it is read from, reduced, the speeds and the pedal spilled to disk. Asked
        once; the other sources' series are released (their files removed)."""
        chosen = {}
        for spn in RUN_SPNS:
            address = self._run_rows.source(spn)
            if address is not None:
                chosen[spn] = (address, self._run_rows.series.pop((spn, address)))
        self._run_rows.remove()  # the other sources' rows go
        self._run_rows = RunRows()
        self._signals = RunSignals(chosen)
        return self._signals

    def drop_run_rows(self) -> None:
        """The run-detection rows released, their temporary files removed."""
        self._run_rows.remove()
        self._run_rows = RunRows()
        if self._signals is not None:
            self._signals.remove()
            self._signals = None

    def run_row_warnings(self) -> list[str]:
        return self._run_rows.warnings(self.file)

    def ranges(self) -> dict[str, list[float]]:
        return dict(self._ranges)

    def close(self) -> Path | None:
        if self.writer is not None:
            self.writer.close()
            self.writer = None
        return self.part

    def discard(self) -> None:
        import contextlib

        self.drop_run_rows()
        self.close()
        if self.part is not None:
            with contextlib.suppress(OSError):
                self.part.unlink()
            self.part = None


def join_parts(path: str, parts: list[Path], schema) -> None:
    """``signals.parquet`` from the files' part files: one part becomes it by a rename; several
    are copied a batch of :data:`SLICE_ROWS` rows at a time (Arrow holds one batch, not a row
    group of a whole chunk)."""
    import os

    import pyarrow.parquet as pq

    if len(parts) == 1:
        os.replace(parts[0], path)  # the same folder: one rename, no copy
        return
    with pq.ParquetWriter(path, schema) as writer:
        if not parts:
            writer.write_table(schema.empty_table())
        for part in parts:
            source = pq.ParquetFile(str(part))
            for batch in source.iter_batches(batch_size=SLICE_ROWS, use_threads=False):
                writer.write_batch(batch)
            source.close()
