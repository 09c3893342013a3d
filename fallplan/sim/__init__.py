"""Closed-loop simulation: replans, scenarios and experiment sweeps."""
