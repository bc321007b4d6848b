"""Baseline washout methods: LQR optimal washout, classical washout, and sensation metrics."""
