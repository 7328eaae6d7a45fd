"""Figures and reports drawn from results (never from inside the simulator)."""
