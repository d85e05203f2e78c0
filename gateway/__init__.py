"""fsgw gateway: the process around the verifier (CAN I/O, validation, cycle, diagnostics, CLI)."""
