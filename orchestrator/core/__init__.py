"""Pure science core: no I/O, no Zenoh, no files.

Dynamics and trim, the RK45 integrator, the adapted-LHS DoE, the Gaussian-process
bank, infill selection and stopping rules. Everything here takes arrays and plain
parameter objects and returns arrays and dataclasses.
"""
