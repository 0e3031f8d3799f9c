"""FMI: the generic pythonfmu adapter, FMU export, and conformance checks."""
