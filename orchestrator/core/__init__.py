"""Pure science core: no I/O, no Zenoh, no files.

Dynamics and trim, the RK45 integrator, the adapted-LHS DoE, the Gaussian-process
bank, infill selection and stopping rules. Everything here takes arrays and plain
parameter objects and returns arrays and dataclasses.
"""

from altraj.orchestrator.core.scipy_lean import defer_numpy_tools

defer_numpy_tools()  # before any module here imports scipy (core/scipy_lean.py)
