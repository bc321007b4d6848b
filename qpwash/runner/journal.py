"""The run journal: one JSON line per finished job, appended and synced to disk.

``DIR/journal.jsonl`` is the source of truth of a run; ``results.csv`` and
``results.parquet`` are rebuilt from it. Each line is
``{"key": ..., "rows": [...]}``, written with one ``write`` call and an
``fsync``, so that a kill loses at most the jobs still in flight: a line
torn by the kill is the last one, is ignored by the reader and cut off
before the next append. A rerun skips every key already in the journal.
"""

from __future__ import annotations

import json
import logging
import os
import threading
from pathlib import Path
from typing import Any

__all__ = ["JOURNAL_NAME", "Journal"]

JOURNAL_NAME = "journal.jsonl"

log = logging.getLogger(__name__)


class Journal:
    """Append-only record of finished jobs in ``directory/journal.jsonl``.

    Parameters
    ----------
    directory
        The run's output directory (created on the first append).
    """

    def __init__(self, directory: str | Path) -> None:
        self.path = Path(directory) / JOURNAL_NAME
        self._lock = threading.Lock()
        self._repaired = False

    def records(self) -> dict[str, dict[str, Any]]:
        """Every complete record, by key (a later line wins over an earlier one)."""
        try:
            data = self.path.read_bytes()
        except FileNotFoundError:
            return {}
        out: dict[str, dict[str, Any]] = {}
        lines = data.split(b"\n")
        # The last element is b"" when the file ends with a newline, else a torn line.
        if lines and lines[-1]:
            log.warning("%s: ignoring an incomplete last line (a run was killed while writing)", self.path)
        for number, line in enumerate(lines[:-1], start=1):
            if not line.strip():
                continue
            try:
                record = json.loads(line)
            except (json.JSONDecodeError, UnicodeDecodeError):
                log.warning("%s:%d: ignoring a line that is not JSON", self.path, number)
                continue
            if (
                not isinstance(record, dict)
                or "key" not in record
                or not isinstance(record.get("rows"), list)
            ):
                log.warning("%s:%d: ignoring a line without 'key' and 'rows'", self.path, number)
                continue
            out[str(record["key"])] = record
        return out

    def rows(self) -> list[dict[str, Any]]:
        """All rows of all records."""
        return [row for record in self.records().values() for row in record["rows"]]

    def _repair(self) -> None:
        """Cut a torn last line off, so that the next record starts on its own line."""
        try:
            with open(self.path, "rb+") as fh:
                fh.seek(0, os.SEEK_END)
                size = fh.tell()
                if size == 0:
                    return
                fh.seek(size - 1)
                if fh.read(1) == b"\n":
                    return
                fh.seek(0)
                data = fh.read()
                fh.truncate(data.rfind(b"\n") + 1)
        except FileNotFoundError:
            pass

    def append(self, record: dict[str, Any]) -> None:
        """Append one record and sync it to disk (thread-safe)."""
        line = json.dumps(record, default=_json_default).encode("utf-8") + b"\n"
        with self._lock:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            if not self._repaired:
                self._repair()
                self._repaired = True
            fd = os.open(self.path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
            try:
                view = memoryview(line)
                while view:
                    view = view[os.write(fd, view) :]
                os.fsync(fd)
            finally:
                os.close(fd)


def _json_default(value: Any) -> Any:
    if hasattr(value, "item"):
        return value.item()
    return str(value)
