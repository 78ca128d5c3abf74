"""The altraj orchestrator: a pure science core (:mod:`altraj.orchestrator.core`) and the
service shell around it (config, evaluators, study loop, store, command line)."""
