"""The LPV gain model C_i(p) of eq. (3): generation by output-error fit
(:mod:`clearance.lpv.fit`, ``clearance fit-lpv``).  The model itself, as the residual
generator evaluates it, is :mod:`clearance.fdd.lpv`."""
