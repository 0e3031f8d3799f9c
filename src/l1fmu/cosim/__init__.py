"""Co-simulation: scenario files, the fixed-step master and its slave backends."""
