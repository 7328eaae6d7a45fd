"""Plants other than our own model that the same loop flies (RotorPy)."""
