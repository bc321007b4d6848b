"""Solver backends (installed as qpwash.solvers)."""
