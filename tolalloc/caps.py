"""The largest inputs tolalloc accepts: every bound that a user can reach, in one place.

Each bound keeps a mistake (a runaway value, a file that is not a file, a grid too fine to
compute) from becoming an out-of-memory, a hang or an overflow deep inside the numbers. Going
past one is an input error (exit 2) whose message names the file or option and the bound. The
docs/reference.md lists them with these values.
"""

from __future__ import annotations

__all__ = [
    "MAX_CHAIN_TRANSFORMS",
    "MAX_EXPRESSION_CHARACTERS",
    "MAX_FILE_BYTES",
    "MAX_GRID_POINTS",
    "MAX_JOBS_PER_CPU",
    "MAX_MAGNITUDE",
    "MAX_MAP_RESOLUTION",
    "MAX_MODEL_TRANSFORMS",
    "MAX_NESTING",
    "MAX_STUDY_CASES",
    "byte_text",
]

MAX_FILE_BYTES = 1 << 20
"""Largest input file read: a problem, a study or a JSON result (1 MiB). [bytes]"""

MAX_EXPRESSION_CHARACTERS = 1000
"""Longest argument of a transform (``la - lz2``, ``2*lc + 5``). [characters]"""

MAX_NESTING = 50
"""Deepest nesting of parentheses and signs in an argument, and of chains inserted into
chains. [levels]"""

MAX_CHAIN_TRANSFORMS = 1000
"""Most elementary transforms in one chain, once ``dh``/``mdh`` and inserted chains are
expanded. [transforms]"""

MAX_MODEL_TRANSFORMS = 10_000
"""Most elementary transforms over all the chains that the outputs use. [transforms]"""

MAX_MAGNITUDE = 1e12
"""Largest magnitude of any value of a problem: lengths [mm], angles [rad], costs and
weights, after conversion to those units. Squares and sums of such values stay far from
floating-point overflow."""

MAX_GRID_POINTS = 10**7
"""Most points of the workspace search's grid: ``grid`` to the power of the number of motion
variables. [points]"""

MAX_MAP_RESOLUTION = 1001
"""Most grid points per variable of an error map (``map --resolution``, ``report
--resolution``). [points]"""

MAX_STUDY_CASES = 100_000
"""Most cases of one study (the product or zip of its sweeps). [cases]"""

MAX_JOBS_PER_CPU = 4
"""Most local worker processes of a study per CPU of the machine (``--jobs``, ``[study]
jobs``). [processes]"""

def byte_text(count: int) -> str:
    """A number of bytes for a reader: ``1 MiB``, ``1.5 KiB``, ``300 bytes``."""
    for unit, size in (("GiB", 1 << 30), ("MiB", 1 << 20), ("KiB", 1 << 10)):
        if count >= size:
            return f"{count / size:.3g} {unit}"
    return f"{count} bytes"
