"""Metrics of recorded runs: per-iteration figures and the convergence criterion."""
