"""l1fmu: L1 adaptive and L1 back-stepping BLF control of an ROV and a single-link manipulator,
packaged as FMI 2.0 co-simulation FMUs, with an fmpy-based co-simulation master."""

__version__ = "0.1.0"
