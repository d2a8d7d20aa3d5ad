"""Run logs: CSV files, TensorBoard event files and the progress bar.

Only the main process (rank 0) writes. CSV rows are appended and flushed one at a time;
when a run resumes from step ``k``, rows after ``k`` (and a row cut short by a crash) are
dropped first, so the log reads as if the run had never stopped.
"""

from __future__ import annotations

import csv
import io
import math
import sys
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from torch.utils.tensorboard import SummaryWriter
from tqdm import tqdm

from mvskit.utils.atomic import atomic_write_text


class CSVLog:
    """A CSV file with a fixed set of columns, set by the first row written.

    Args:
        path: the file.
        resume_step: when resuming, keep only the complete rows with ``step <= resume_step``.
    """

    def __init__(self, path: Path, resume_step: int | None = None) -> None:
        self.path = path
        self.columns: list[str] | None = None
        if resume_step is not None and path.is_file():
            self._truncate(resume_step)
        elif path.is_file():
            path.unlink()

    def _truncate(self, step: int) -> None:
        text = self.path.read_text(encoding="utf-8")
        reader = csv.reader(io.StringIO(text))
        rows = list(reader)
        if not rows:
            return
        header, body = rows[0], rows[1:]
        keep = []
        for row in body:
            if len(row) != len(header):
                continue  # cut short by a crash
            try:
                if int(row[header.index("step")]) <= step:
                    keep.append(row)
            except (ValueError, IndexError):
                continue
        out = io.StringIO()
        writer = csv.writer(out, lineterminator="\n")
        writer.writerow(header)
        writer.writerows(keep)
        atomic_write_text(self.path, out.getvalue())
        self.columns = header

    def write(self, row: Mapping[str, Any]) -> None:
        new = not self.path.is_file() or self.path.stat().st_size == 0
        if self.columns is None:
            self.columns = list(row)
        values = [_fmt(row.get(c, "")) for c in self.columns]
        self.path.parent.mkdir(parents=True, exist_ok=True)
        with self.path.open("a", encoding="utf-8", newline="") as f:
            writer = csv.writer(f, lineterminator="\n")
            if new:
                writer.writerow(self.columns)
            writer.writerow(values)
            f.flush()


def _fmt(value: Any) -> str:
    if isinstance(value, float):
        return "nan" if math.isnan(value) else f"{value:.8g}"
    return str(value)


class TensorBoardLog:
    """Scalars to TensorBoard event files (``purge_step`` drops events after a resume)."""

    def __init__(self, folder: Path, resume_step: int | None = None) -> None:
        purge = None if resume_step is None else resume_step + 1
        self.writer = SummaryWriter(log_dir=str(folder), purge_step=purge)

    def scalars(self, prefix: str, values: Mapping[str, float], step: int) -> None:
        for key, value in values.items():
            if isinstance(value, int | float) and math.isfinite(value):
                self.writer.add_scalar(f"{prefix}/{key}", value, step)
        self.writer.flush()

    def close(self) -> None:
        self.writer.close()


def progress(total: int, initial: int, desc: str, enabled: bool) -> Any:
    """A tqdm bar on stderr (a no-op object when disabled)."""
    return tqdm(
        total=total,
        initial=initial,
        desc=desc,
        disable=not enabled,
        dynamic_ncols=True,
        file=sys.stderr,
        unit="step",
    )
