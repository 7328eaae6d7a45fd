"""The speed targets, printed beside the figures by the benchmarks that measure them."""

from __future__ import annotations


def target_line(name, value, unit, target, at_least):
    """``target.NAME: value unit (target >= / <= T: met | NOT met)``, one line per target.

    Examples
    --------
    >>> target_line("x", 2.5e6, "vehicle-steps/s", 2e6, at_least=True)
    'target.x: 2.5e+06 vehicle-steps/s (target >= 2e+06: met)'
    """
    met = value >= target if at_least else value <= target
    return (f"target.{name}: {value:.3g} {unit} (target {'>=' if at_least else '<='} "
            f"{target:.3g}: {'met' if met else 'NOT met'})")
