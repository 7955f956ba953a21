"""The sweep's table: one CSV row per finished run, appended durably, read back by pandas.

Each row is written and flushed as soon as its run is done, so a killed sweep loses at most the runs
in flight; a row torn by the kill (no final newline) is cut off when the table is reopened. The file
is fsync'ed at most once per :data:`SYNC_EVERY_S` and when the sweep ends (:meth:`RunTable.sync`), so
a crash of the machine loses at most that many seconds of rows (an fsync per row can cost more than
the run on a busy disk).
Floats are written with ``repr`` (the shortest text that reads back to the same double), so
``pandas.read_csv`` (:func:`read`; pandas 3 parses floats exactly) returns every value bit for bit.
"""

from __future__ import annotations

import csv
import io
import os
import time
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    import pandas as pd


#: Longest time between two fsyncs of the table while rows are appended [s].
SYNC_EVERY_S = 1.0


class TableError(ValueError):
    """The output file is not a table of this sweep (its columns differ)."""


def _cell(value: object) -> object:
    if value is None:
        return ""
    if isinstance(value, float):
        return repr(value)
    return value


class RunTable:
    """Append-only CSV of sweep rows with a fixed header (the first row's keys)."""

    def __init__(self, path: Path) -> None:
        """Open ``path`` (created on the first row), cut a torn last line and read the finished run ids."""
        self.path = path
        self.columns: list[str] | None = None
        self.done: set[str] = set()
        self._unsynced = False
        self._synced_at = time.monotonic()
        if path.exists() and path.stat().st_size > 0:
            data = path.read_bytes()
            if not data.endswith(b"\n"):
                # A row torn by a kill: drop it, its run is redone.
                with path.open("r+b") as f:
                    f.truncate(data.rfind(b"\n") + 1)
                    f.flush()
                    os.fsync(f.fileno())
                data = data[: data.rfind(b"\n") + 1]
            reader = csv.reader(io.StringIO(data.decode("utf-8")))
            header = next(reader, None)
            if header:
                self.columns = header
                index = header.index("run_id") if "run_id" in header else -1
                if index < 0:
                    msg = f"{path}: not a sweep table (no run_id column)"
                    raise TableError(msg)
                self.done = {row[index] for row in reader if len(row) == len(header)}

    def check_columns(self, leading: Sequence[str]) -> None:
        """Refuse a table whose leading columns (ids and swept keys) are not ``leading``."""
        if self.columns is not None and self.columns[: len(leading)] != list(leading):
            msg = (
                f"{self.path} holds another sweep (columns {', '.join(self.columns[: len(leading)])}, "
                f"this sweep: {', '.join(leading)}): choose another --out"
            )
            raise TableError(msg)

    def append(self, rows: Sequence[dict[str, object]]) -> None:
        """Append rows (and the header first, for a new table); flushed when this returns, fsync'ed if it is time."""
        if not rows:
            return
        new = self.columns is None
        if new:
            self.columns = list(rows[0])
        columns = self.columns
        assert columns is not None
        for row in rows:
            if list(row) != columns:
                msg = f"{self.path}: a row's columns differ from the table's header"
                raise TableError(msg)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        with self.path.open("a", encoding="utf-8", newline="") as f:
            writer = csv.writer(f, lineterminator="\n")
            if new:
                writer.writerow(columns)
            for row in rows:
                writer.writerow([_cell(row[c]) for c in columns])
                self.done.add(str(row["run_id"]))
            f.flush()
            self._unsynced = True
            if time.monotonic() - self._synced_at >= SYNC_EVERY_S:
                self._fsync(f.fileno())

    def _fsync(self, fd: int) -> None:
        os.fsync(fd)
        self._unsynced = False
        self._synced_at = time.monotonic()

    def sync(self) -> None:
        """Make every appended row durable (fsync); call it when the sweep ends."""
        if self._unsynced:
            with self.path.open("rb") as f:
                self._fsync(f.fileno())


def read(path: Path) -> pd.DataFrame:
    """The table as a DataFrame, floats bit for bit as the runs returned them."""
    import pandas as pd

    return pd.read_csv(path)
