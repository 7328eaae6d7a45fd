"""Studies built on simulations: the paper, tuning, Monte Carlo campaigns."""
