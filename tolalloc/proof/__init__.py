"""The mathematics of proofs: interval evaluation, enclosures, bounds and the branch and bound.

Nothing here knows of problem files: the functions take CasADi functions, boxes, tolerance
vectors and callbacks, and return proven bounds.

- :mod:`~tolalloc.proof.intervals`: interval evaluation of CasADi expression graphs, rounded
  outward;
- :mod:`~tolalloc.proof.enclosures`: natural, centred (mean value) and second-order Taylor
  enclosures of a Jacobian over boxes;
- :mod:`~tolalloc.proof.directions`: direction grids with proven covering angles, and planar
  frames;
- :mod:`~tolalloc.proof.bounds`: upper bounds of scalar and vector worst cases over boxes;
- :mod:`~tolalloc.proof.branch_and_bound`: proven maxima over a box (:func:`certified_maxima`).
"""

from __future__ import annotations

from .bounds import (
    scalar_worst_case_bounds,
    scalar_worst_case_bounds_centred,
    vector_worst_case_bounds,
    vector_worst_case_bounds_centred,
    vector_worst_case_bounds_refined,
)
from .branch_and_bound import CertifiedMaximum, certified_maxima, certified_maximum
from .directions import Frames, circle_grid, direction_grid, planar_frames
from .enclosures import CentredEnclosure, CentredParts, JacobianEnclosure, with_parts
from .intervals import IntervalFunction, restrict_inputs

__all__ = [
    "CentredEnclosure",
    "CentredParts",
    "CertifiedMaximum",
    "Frames",
    "IntervalFunction",
    "JacobianEnclosure",
    "certified_maxima",
    "certified_maximum",
    "circle_grid",
    "direction_grid",
    "planar_frames",
    "restrict_inputs",
    "scalar_worst_case_bounds",
    "scalar_worst_case_bounds_centred",
    "vector_worst_case_bounds",
    "vector_worst_case_bounds_centred",
    "vector_worst_case_bounds_refined",
    "with_parts",
]
