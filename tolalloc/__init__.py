"""tolalloc: least-cost manufacturing tolerances for kinematic chains, proven over the workspace.

The package imports nothing heavy at start-up; the numerical modules load on first use.
"""

from __future__ import annotations

__version__ = "0.1.0"
