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
        self.rows: list[dict[str, Any]] = []
        if self.csv_path.exists():
            with open(self.csv_path, newline="") as file:
                self.rows = [dict(r) for r in csv.DictReader(file)]
        self._writer = None
        if tensorboard:
            try:
                from torch.utils.tensorboard import SummaryWriter
            except ImportError:
                SummaryWriter = None
            if SummaryWriter is not None:
                self._writer = SummaryWriter(str(self.directory / "tb"))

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
