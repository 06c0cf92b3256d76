"""Per-frame systems of oslecs: one stage per module, each a checked public function and a numba kernel.

The order of the frame's stages is written once, in :mod:`systems.schedule`.
"""
