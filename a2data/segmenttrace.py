"""What a trace of a segment over a mask of grid cells answers: the outcomes of
:meth:`a2data.navmap.ClearanceField.trace` and of its compiled loop,
:func:`a2data.lineofsight.trace`, and the margin both keep from cells outside the mask.

Its own module, below both: the map defines the contract, the compiled loop (imported
lazily, for numba's start-up) fulfils it, and neither imports the other for it.
"""

from __future__ import annotations

FREE_RADIUS_EPSILON = 1e-9
"""Margin (m) taken off every free radius, far above the rounding of sample points."""

#: Trace outcomes.
BLOCKED, SAMPLES_FREE, SEGMENT_CLEAR = 0, 1, 2
