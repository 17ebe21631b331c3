"""Training logs: ``log.csv`` (one continuous file across resumes) and TensorBoard."""

from __future__ import annotations

import csv
from pathlib import Path
from typing import Any


class TrainLogger:
    """Log rows to ``<dir>/log.csv`` (rewritten with the union of columns) and TensorBoard.

    An existing ``log.csv`` is read back, so a resumed run keeps one continuous log.
    """

    def __init__(self, directory: str | Path, tensorboard: bool = True) -> None:
        self.directory = Path(directory)
        self.directory.mkdir(parents=True, exist_ok=True)
        self.csv_path = self.directory / "log.csv"
        self.tensorboard = tensorboard
        self.rows: list[dict[str, Any]] = []
        if self.csv_path.exists():
            with open(self.csv_path, newline="") as file:
                self.rows = [dict(r) for r in csv.DictReader(file)]
        self._writer: Any = None
        self._open_writer(None)

    def _open_writer(self, purge_step: int | None) -> None:
        if not self.tensorboard:
            return
        try:
            from torch.utils.tensorboard import SummaryWriter
        except ImportError:
            return
        if self._writer is not None:
            self._writer.close()
        self._writer = SummaryWriter(str(self.directory / "tb"), purge_step=purge_step)

    def resume_at(self, step: int) -> None:
        """A run resumed at update ``step``: forget rows after it (CSV) and hide the killed
        run's TensorBoard events after it (``purge_step``), so no step is logged twice."""
        if step <= 0:
            return
        self.rows = [r for r in self.rows if int(float(r["step"])) <= step]
        self._open_writer(step + 1)

    def log(self, row: dict[str, float]) -> None:
        self.rows = [r for r in self.rows if int(float(r["step"])) < row["step"]] + [row]
        fields = list(dict.fromkeys(k for r in self.rows for k in r))
        tmp = self.csv_path.with_suffix(".tmp")
        with open(tmp, "w", newline="") as file:
            writer = csv.DictWriter(file, fieldnames=fields)
            writer.writeheader()
            writer.writerows(self.rows)
        tmp.replace(self.csv_path)
        if self._writer is not None:
            for key, value in row.items():
                if key != "step":
                    self._writer.add_scalar(key, value, int(row["step"]))
            self._writer.flush()

    def close(self) -> None:
        if self._writer is not None:
            self._writer.close()


def format_duration(seconds: float) -> str:
    """``75`` → ``"1 min 15 s"``; ``4000`` → ``"1 h 07 min"``."""
    seconds = max(0.0, seconds)
    if seconds < 60:
        return f"{seconds:.0f} s"
    if seconds < 3600:
        return f"{int(seconds // 60)} min {int(seconds % 60):02d} s"
    return f"{int(seconds // 3600)} h {int(seconds % 3600 // 60):02d} min"
