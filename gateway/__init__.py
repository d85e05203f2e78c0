"""fsgw gateway: the process around the verifier (CAN I/O, validation, cycle, diagnostics, CLI)."""

import os as _os

# One BLAS thread unless the caller chose otherwise (effective only if numpy is not loaded yet): the
# verifier's matrices are small and BLAS worker threads contend with the cycle's threads on a small box
# (measured in the soak with two threads: QP polishes of up to 22 ms; with one, none above 8 ms).
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    _os.environ.setdefault(_var, "1")
