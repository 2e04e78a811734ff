"""Rows of the general simulation kernel's block state.

Offsets into one flat array of ``_BLOCK`` values per row (see
:mod:`tuner.simulator`): module-level ints are compile-time constants to numba, so
every row is a fixed offset from one pointer and the compiler proves the rows
apart, which lets it vectorise the loops over a block's triples. ``_GZ`` is the
first of the plant's state rows (two sets, alternating by step parity).
"""

_BLOCK = 64  # gain triples per block: measured fastest (state stays in L1)

(_GX, _GE1, _GE2, _GS, _GKP, _GKI, _GKD, _GKB, _GDF, _GAW, _GIPREV, _GWPREV, _GWA, _GV,
 _GEK, _GWK, _GAK, _GLEAD, _GKPEAK, _GKOUT, _GK10, _GK90, _GIAE, _GISE, _GITAE, _GEFF,
 _GPEAKW, _GWSUM, _GWSQ, _GNSAT, _GEMAX, _GZ) = range(0, 32 * _BLOCK, _BLOCK)
_G_ACC_ROWS = (_GLEAD, _GKPEAK, _GKOUT, _GK10, _GK90, _GIAE, _GISE, _GITAE, _GEFF, _GPEAKW,
               _GWSUM, _GWSQ, _GNSAT, _GX, _GEMAX)

__all__ = ["_BLOCK", "_GX", "_GE1", "_GE2", "_GS", "_GKP", "_GKI", "_GKD", "_GKB", "_GDF", "_GAW",
           "_GIPREV", "_GWPREV", "_GWA", "_GV", "_GEK", "_GWK", "_GAK", "_GLEAD", "_GKPEAK",
           "_GKOUT", "_GK10", "_GK90", "_GIAE", "_GISE", "_GITAE", "_GEFF", "_GPEAKW", "_GWSUM",
           "_GWSQ", "_GNSAT", "_GEMAX", "_GZ", "_G_ACC_ROWS"]
