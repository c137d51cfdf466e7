"""What a run says about itself: warnings, counts and the subject it fitted
(``output/summary.json``)."""

from __future__ import annotations

import json
import sys
from dataclasses import dataclass, field
from pathlib import Path


@dataclass
class RunSummary:
    frames: int = 0
    cameras: list[str] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    counts: dict[str, int] = field(default_factory=dict)
    seconds: float = 0.0
    #: the subject the IK fitted: its link lengths and offsets (m, BodyDims; the BVH's
    #: skeleton) and where the shoulders' breadth came from ("slices", "reach" or "prior")
    subject: dict = field(default_factory=dict)
    #: live runs: frame rate, latency and per-stage timings (runtime/live.py)
    live: dict = field(default_factory=dict)
    #: print each warning to stderr as it comes (the live status line prints them itself)
    echo: bool = True

    def warn(self, text: str) -> None:
        self.warnings.append(text)
        if self.echo:
            print(f"blobmocap: warning: {text}", file=sys.stderr)

    def count(self, key: str, n: int = 1) -> None:
        self.counts[key] = self.counts.get(key, 0) + n

    def as_dict(self) -> dict:
        out = {k: v for k, v in self.__dict__.items() if k != "echo"}
        if not out["live"]:
            del out["live"]
        return out

    def write(self, path: Path) -> None:
        """Write the summary as JSON, through a temporary file (a kill leaves the old one)."""
        import os  # noqa: PLC0415

        tmp = path.with_name(f".{path.name}.tmp")
        tmp.write_text(json.dumps(self.as_dict(), indent=2))
        os.replace(tmp, path)
