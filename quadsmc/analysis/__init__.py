"""Analyses of finished runs: the paper's Lyapunov bounds checked against them."""
