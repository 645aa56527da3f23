"""Simulation and evaluation: the plant, scenarios, runs, metrics and figures."""
