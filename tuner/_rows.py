"""Rows of the general simulation kernel's block state.

Offsets into one flat array of ``_BLOCK`` values per row (see
:mod:`tuner.simulator`): module-level ints are compile-time constants to numba, so
every row is a fixed offset from one pointer and the compiler proves the rows
apart, which lets it vectorise the loops over a block's triples. ``_GZ`` is the
first of the plant's state rows (two sets, alternating by step parity).
"""

_BLOCK = 64  # gain triples per block: measured fastest (state stays in L1)

# What each row holds, per triple of the block:
#   _GX      the plant output x_k             _GE1, _GE2  the errors e_{m-1}, e_{m-2}
#   _GS      the integral's running sum       _GKP, _GKI, _GKD  the gains
#   _GKB     the back-calculation gain        _GDF        the filtered derivative
#   _GAW     the anti-windup correction       _GIPREV     the last integral (clamping)
#   _GWPREV  the last rate-limited command    _GWA        the motor lag's output
#   _GV      the plant input of this step     _GWK, _GAK  this step's command and |e|
#   _GNB, _GCW  1 - b and 1 - c, the set-point weights' complements (2-DOF PID)
#   _GKFF, _GKDFF  the reference and measured-disturbance feedforward gains
#   _GALPHA  the derivative filter's coefficient h/(Tf + h) (a tuned filter)
#   _GQ1, _GQ2  the weighted errors ki*e of m-1, m-2 (a gain schedule's integral)
# and the metrics' accumulators (tuner.metrics.ACC, in the order of _G_ACC_ROWS):
#   _GLEAD   the largest lead past the set-point  _GKPEAK  its sample
#   _GKOUT   the last sample outside the band     _GK10, _GK90  first reach of 10 %, 90 %
#   _GIAE, _GISE, _GITAE, _GEFF  the error and effort sums
#   _GPEAKW, _GWSUM, _GWSQ  peak, sum and sum of squares of the command
#   _GNSAT   saturated steps                      _GEMAX   the largest |e|
# _GZ is the first of the plant's state rows.

(_GX, _GE1, _GE2, _GS, _GKP, _GKI, _GKD, _GKB, _GDF, _GAW, _GIPREV, _GWPREV, _GWA, _GV,
 _GWK, _GAK, _GLEAD, _GKPEAK, _GKOUT, _GK10, _GK90, _GIAE, _GISE, _GITAE, _GEFF,
 _GPEAKW, _GWSUM, _GWSQ, _GNSAT, _GEMAX, _GNB, _GCW, _GKFF, _GKDFF, _GALPHA, _GQ1, _GQ2,
 _GZ) = range(0, 38 * _BLOCK, _BLOCK)
_G_ACC_ROWS = (_GLEAD, _GKPEAK, _GKOUT, _GK10, _GK90, _GIAE, _GISE, _GITAE, _GEFF, _GPEAKW,
               _GWSUM, _GWSQ, _GNSAT, _GX, _GEMAX)


def layout_stamp():
    """A short fingerprint of the layout above.

    numba's disk cache keys a compiled function on its own source file, not on the
    globals it reads, so a kernel cached before a row moved would be loaded with
    the old offsets. The files that compile against these rows
    (``tuner/simulator.py`` and the generated ``tuner/_plant_steps.py``) carry this
    stamp in a comment; a test checks it, so a layout change changes their source
    and with it their cache keys.
    """
    import hashlib

    rows = {name: value for name, value in globals().items()
            if name == "_BLOCK" or name.startswith("_G")}
    return hashlib.sha256(repr(sorted(rows.items())).encode()).hexdigest()[:16]


__all__ = ["layout_stamp"]  # the rows are the kernels' own: imported by name
