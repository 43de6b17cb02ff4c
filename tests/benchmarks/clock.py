"""What the benchmarks share (run as scripts from this directory): a timer, and where the
example problems are."""

from __future__ import annotations

import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def problem_path(name: str) -> Path:
    """A problem given by path, or by its name under problems/ (``.toml`` optional)."""
    given = Path(name)
    if given.suffix == ".toml" and (given.exists() or given.is_absolute()):
        return given
    return ROOT / "problems" / (given.name if given.suffix == ".toml" else f"{name}.toml")


class Clock:
    """Wall (perf_counter) and cpu (process_time) seconds of a block."""

    def __enter__(self) -> Clock:
        self.wall, self.cpu = time.perf_counter(), time.process_time()
        return self

    def __exit__(self, *_: object) -> None:
        self.wall = time.perf_counter() - self.wall
        self.cpu = time.process_time() - self.cpu
