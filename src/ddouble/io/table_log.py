"""Column-oriented run logs written as Parquet (one row per logged control step).

A run with a folder also streams its rows, as they come, to ``log.partial.arrows``
(:class:`PartialLogWriter`): an Arrow IPC *stream*, one record batch a second, readable up
to its last complete batch even when the run was killed (a Parquet file without its footer
is not).  :func:`read_log` reads either form.
"""

from __future__ import annotations

import time
import warnings
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq


class TableLog:
    """Accumulates rows of named scalars and writes them as one Parquet table."""

    def __init__(self) -> None:
        self._columns: dict[str, list[Any]] = {}
        self._rows = 0

    def append(self, row: dict[str, Any]) -> None:
        """Add a row; every row must carry the same keys as the first."""
        if self._rows == 0:
            self._columns = {k: [] for k in row}
        elif row.keys() != self._columns.keys():
            missing = set(self._columns) ^ set(row)
            raise ValueError(f"log row keys differ from the first row's: {sorted(missing)}")
        for k, v in row.items():
            self._columns[k].append(v)
        self._rows += 1

    def __len__(self) -> int:
        return self._rows

    def column(self, name: str) -> np.ndarray:
        """One column as an array."""
        return np.asarray(self._columns[name])

    def columns(self) -> list[str]:
        return list(self._columns)

    def add_column(self, name: str, values: Any) -> None:
        """Add (or replace) a whole column of ``len(self)`` values."""
        values = list(values)
        if len(values) != self._rows:
            raise ValueError(f"column {name!r} has {len(values)} values for {self._rows} rows")
        self._columns[name] = values

    def to_arrow(self, metadata: dict[str, str] | None = None) -> pa.Table:
        table = pa.table({k: pa.array(v) for k, v in self._columns.items()})
        if metadata:
            table = table.replace_schema_metadata({**(table.schema.metadata or {}), **metadata})
        return table

    def to_pandas(self):
        """The log as a ``pandas.DataFrame`` (pandas is not a dependency of ddouble).

        Raises:
            ImportError: pandas is not installed; the message says how to get it (or use
                :meth:`to_arrow`, which needs nothing more).
        """
        try:
            import pandas  # noqa: F401
        except ImportError:
            raise ImportError(
                "TableLog.to_pandas needs pandas, which ddouble does not install: "
                "pip install pandas (or use log.to_arrow(), a pyarrow Table)"
            ) from None
        return self.to_arrow().to_pandas()

    def write(self, path: str | Path, metadata: dict[str, str] | None = None) -> Path:
        """Write the log to ``path`` (Parquet, zstd)."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        pq.write_table(self.to_arrow(metadata), path, compression="zstd")
        return path


#: The file a run folder's rows stream to until ``log.parquet`` is written.
PARTIAL_LOG_NAME = "log.partial.arrows"


class PartialLogWriter:
    """Appends log rows to an Arrow IPC stream, one record batch every ``every_s`` (wall).

    The schema is the first batch's (column types as :meth:`TableLog.to_arrow` infers
    them); later batches are cast to it.  Each batch is flushed to the OS at once, so a
    killed process loses at most the rows since the last batch.  A row it cannot write
    (a type that does not fit) stops the stream with a warning, never the run.
    """

    def __init__(self, path: str | Path, every_s: float = 1.0) -> None:
        self.path = Path(path)
        self.every_s = every_s
        self.rows_written = 0
        self._pending: list[dict[str, Any]] = []
        self._file: Any = None
        self._writer: Any = None
        self._schema: pa.Schema | None = None
        self._last_flush = time.monotonic()
        self._broken = False

    def append(self, row: dict[str, Any]) -> None:
        if not self._broken:
            self._pending.append(row)
            self.maybe_flush()

    def maybe_flush(self) -> None:
        """Write the pending rows if ``every_s`` has passed since the last batch."""
        if time.monotonic() - self._last_flush >= self.every_s:
            self.flush()

    def flush(self) -> None:
        self._last_flush = time.monotonic()
        if not self._pending or self._broken:
            return
        rows, self._pending = self._pending, []
        try:
            keys = list(rows[0])
            cols = {k: [r[k] for r in rows] for k in keys}
            if self._schema is None:
                batch = pa.record_batch({k: pa.array(v) for k, v in cols.items()})
                self._schema = batch.schema
                self.path.parent.mkdir(parents=True, exist_ok=True)
                self._file = open(self.path, "wb")
                self._writer = pa.ipc.new_stream(self._file, self._schema)
            else:
                arrays = [pa.array(cols[f.name], type=f.type) for f in self._schema]
                batch = pa.record_batch(arrays, schema=self._schema)
            self._writer.write_batch(batch)
            self._file.flush()
            self.rows_written += len(rows)
        except (pa.ArrowException, KeyError, ValueError, TypeError, OSError) as exc:
            self._broken = True
            warnings.warn(f"stopped streaming the log to {self.path}: {exc}", stacklevel=1)

    def close(self) -> None:
        """Write the last rows and end the stream (the file stays: the caller removes it
        once ``log.parquet`` is written)."""
        self.flush()
        if self._writer is not None:
            try:
                self._writer.close()
                self._file.close()
            except (pa.ArrowException, OSError):
                pass
            self._writer = None


def read_partial_log(path: str | Path) -> pa.Table:
    """The complete record batches of a (possibly truncated) partial log."""
    batches = []
    with open(path, "rb") as f:
        try:
            reader = pa.ipc.open_stream(f)
        except (pa.ArrowInvalid, OSError) as exc:
            raise ValueError(f"{path} is not a readable partial log: {exc}") from exc
        schema = reader.schema
        while True:
            try:
                batches.append(reader.read_next_batch())
            except StopIteration:
                break
            except (pa.ArrowInvalid, OSError):
                break  # the batch the run was writing when it died
    return pa.Table.from_batches(batches, schema=schema)


def read_log(path: str | Path) -> pa.Table:
    """Read a Parquet log, or a run's partial log (``log.partial.arrows``, the rows up to
    the last second of a killed run), with a clear error for a missing or corrupt file."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"log not found: {path}")
    if path.suffix == ".arrows":
        return read_partial_log(path)
    try:
        return pq.read_table(path)
    except (pa.ArrowInvalid, OSError) as exc:
        raise ValueError(f"{path} is not a readable Parquet log: {exc}") from exc


def read_log_schema(path: str | Path) -> pa.Schema:
    """The schema of a log :func:`read_log` reads (only the file's footer or stream
    header), with the same clear errors."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"log not found: {path}")
    if path.suffix == ".arrows":
        try:
            with open(path, "rb") as f:
                return pa.ipc.open_stream(f).schema
        except (pa.ArrowInvalid, OSError) as exc:
            raise ValueError(f"{path} is not a readable partial log: {exc}") from exc
    try:
        return pq.read_schema(path)
    except (pa.ArrowInvalid, OSError) as exc:
        raise ValueError(f"{path} is not a readable Parquet log: {exc}") from exc
