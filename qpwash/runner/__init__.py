"""Experiment runner: grids of scenarios x N x backends, results table, reports, recommendation."""
