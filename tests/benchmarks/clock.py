"""A timer shared by the benchmarks (run as scripts from this directory)."""

from __future__ import annotations

import time


class Clock:
    """Wall (perf_counter) and cpu (process_time) seconds of a block."""

    def __enter__(self) -> Clock:
        self.wall, self.cpu = time.perf_counter(), time.process_time()
        return self

    def __exit__(self, *_: object) -> None:
        self.wall = time.perf_counter() - self.wall
        self.cpu = time.process_time() - self.cpu
