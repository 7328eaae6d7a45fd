"""The discrete-time loop, its results and the metrics computed from them."""
