"""Incremental CSV writing: a header, then one flushed row per frame.

Every output table is written this way so that a killed run keeps every frame it had
finished. NaN is written as ``nan`` (pandas and numpy read it back).
"""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

import numpy as np


class CsvWriter:
    def __init__(self, path: Path, columns: Sequence[str], *, precision: int = 5) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.columns = list(columns)
        self._fmt = f"{{:.{precision}f}}"
        self._f = open(self.path, "w", encoding="utf-8", newline="")
        self._f.write(",".join(self.columns) + "\n")
        self._f.flush()

    def _cell(self, v) -> str:
        if isinstance(v, (int, np.integer)):
            return str(int(v))
        if isinstance(v, str):
            return v
        fv = float(v)
        return "nan" if not np.isfinite(fv) else self._fmt.format(fv)

    def write(self, row: Sequence) -> None:
        if len(row) != len(self.columns):
            raise ValueError(f"{self.path.name}: expected {len(self.columns)} values, got {len(row)}")
        self._f.write(",".join(self._cell(v) for v in row) + "\n")
        self._f.flush()

    def close(self) -> None:
        if not self._f.closed:
            self._f.close()

    def __enter__(self) -> "CsvWriter":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def read_csv(path: Path) -> tuple[list[str], np.ndarray]:
    """Read a numeric CSV written by CsvWriter: (columns, (N, K) float64)."""
    path = Path(path)
    with open(path, encoding="utf-8") as f:
        header = f.readline().strip().split(",")
    data = np.genfromtxt(path, delimiter=",", skip_header=1, dtype=np.float64, ndmin=2)
    if data.size == 0:
        data = np.zeros((0, len(header)))
    return header, data
