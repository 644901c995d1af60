"""Column-oriented run logs written as Parquet (one row per logged control step).

A run with a folder also streams its rows, as they come, to ``log.partial.arrows``
(:class:`PartialLogWriter`): an Arrow IPC *stream*, one record batch a second, readable up
to its last complete batch even when the run was killed (a Parquet file without its footer
is not).  Beside it, ``log.partial.jsonl`` holds what arrives apart from the rows — the
estimates (columns keyed by the step they estimate) and the sync events — one JSON line
each, flushed with every batch.  :func:`read_log` reads either form; for a partial log it
merges the estimates into their rows and puts the events in the schema metadata, as
``log.parquet`` has them.
"""

from __future__ import annotations

import json
import math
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


def partial_side_path(path: str | Path) -> Path:
    """The side file of a partial log: its estimates and events (JSON lines)."""
    return Path(path).with_suffix(".jsonl")


def remove_partial_log(folder: str | Path) -> None:
    """Remove a run folder's partial log and its side file (once ``log.parquet`` holds
    everything they did)."""
    partial = Path(folder) / PARTIAL_LOG_NAME
    partial.unlink(missing_ok=True)
    partial_side_path(partial).unlink(missing_ok=True)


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
        self._side_pending: list[str] = []
        self._side: Any = None
        self._side_broken = False

    def append(self, row: dict[str, Any]) -> None:
        if not self._broken:
            self._pending.append(row)
            self.maybe_flush()

    def add_columns(self, step: int, values: dict[str, float]) -> None:
        """Columns for the row of ``step`` that arrive after it (an estimate): merged into
        that row when the partial log is read.  Non-finite values are written as null."""
        clean = {k: (float(v) if math.isfinite(float(v)) else None) for k, v in values.items()}
        self._side_pending.append(json.dumps({"step": int(step), "columns": clean}))

    def add_event(self, event: tuple[int, float, str]) -> None:
        """A sync event ``(step, wall time s, text)``, as ``log.parquet``'s metadata keeps it."""
        step, wall_s, text = event
        self._side_pending.append(json.dumps({"event": [int(step), float(wall_s), str(text)]}))

    def maybe_flush(self) -> None:
        """Write the pending rows if ``every_s`` has passed since the last batch."""
        if time.monotonic() - self._last_flush >= self.every_s:
            self.flush()

    def flush(self) -> None:
        self._last_flush = time.monotonic()
        self._flush_side()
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

    def _flush_side(self) -> None:
        if not self._side_pending or self._side_broken:
            self._side_pending = []
            return
        lines, self._side_pending = self._side_pending, []
        try:
            if self._side is None:
                self.path.parent.mkdir(parents=True, exist_ok=True)
                self._side = open(partial_side_path(self.path), "w", encoding="utf-8")
            self._side.write("".join(line + "\n" for line in lines))
            self._side.flush()
        except OSError as exc:
            warnings.warn(f"stopped writing {partial_side_path(self.path)}: {exc}", stacklevel=1)
            self._side_pending = []
            self._side_broken = True

    def close(self) -> None:
        """Write the last rows and end the stream (the files stay: the caller removes them
        once ``log.parquet`` is written)."""
        self.flush()
        if self._side is not None:
            try:
                self._side.close()
            except OSError:
                pass
            self._side = None
        if self._writer is not None:
            try:
                self._writer.close()
                self._file.close()
            except (pa.ArrowException, OSError):
                pass
            self._writer = None


def read_partial_side(path: str | Path) -> tuple[dict[int, dict[str, Any]], list[list[Any]]]:
    """The side file of partial log ``path``: ``({step: columns}, [[step, wall_s, text]])``
    (empty when there is none; a line cut short by a kill is skipped)."""
    columns: dict[int, dict[str, Any]] = {}
    events: list[list[Any]] = []
    side = partial_side_path(path)
    if not side.is_file():
        return columns, events
    with open(side, encoding="utf-8", errors="replace") as f:
        for line in f:
            try:
                item = json.loads(line)
            except ValueError:
                continue
            if not isinstance(item, dict):
                continue
            if isinstance(item.get("columns"), dict) and isinstance(item.get("step"), int):
                columns[item["step"]] = item["columns"]
            elif isinstance(item.get("event"), list) and len(item["event"]) == 3:
                events.append(item["event"])
    return columns, events


def _merge_side(table: pa.Table, path: str | Path) -> pa.Table:
    columns, events = read_partial_side(path)
    if columns and "step" in table.column_names:
        steps = table.column("step").to_pylist()
        names = list(dict.fromkeys(k for cols in columns.values() for k in cols))
        for name in names:
            if name in table.column_names:
                continue
            values = [
                v if (v := columns.get(int(s), {}).get(name)) is not None else np.nan for s in steps
            ]
            table = table.append_column(name, pa.array(values, pa.float64()))
    if events:
        meta = {**(table.schema.metadata or {}), b"events": json.dumps(events).encode()}
        table = table.replace_schema_metadata(meta)
    return table


def read_partial_log(path: str | Path) -> pa.Table:
    """The complete record batches of a (possibly truncated) partial log, with the
    estimates of its side file merged into their rows and its events in the metadata."""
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
    return _merge_side(pa.Table.from_batches(batches, schema=schema), path)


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
