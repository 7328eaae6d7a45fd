"""Tables on disk (CSV beside Parquet) and the one spelling of a missing value per format.

Every table quadsmc writes for other tools (campaign runs, summaries and draws, benchmark
figures) is written twice, atomically: ``NAME.csv`` for eyes and spreadsheets, ``NAME.parquet``
(pyarrow) for 10⁵ rows and more, with the dtypes kept (integers stay integers, names strings,
values float64).

Missing values and "never" (docs/metrics.md):

=============  ========================  =======================
format         missing (NaN)             never happens (+inf)
=============  ========================  =======================
CSV            empty field               ``inf``
Parquet        NaN (float64)             inf
NetCDF         NaN                       inf
Markdown/HTML  ``—``                     ``never``
console        ``—``                     ``never``
=============  ========================  =======================
"""

from __future__ import annotations

import math
from pathlib import Path

__all__ = ["MISSING", "NEVER", "write_csv", "read_csv", "write_table", "read_table",
           "text_value"]

#: How text outputs (Markdown, HTML, console) write a missing value.
MISSING = "—"
#: How text outputs write a time that never comes (+inf: never settles, never rises).
NEVER = "never"
_FLOAT = "%.17g"  # round-trips every float64


def text_value(v, fmt: str = ".3g", scale: float = 1.0) -> str:
    """A number for Markdown, HTML or the console: :data:`MISSING` for NaN/None, :data:`NEVER`
    for +inf.

    Examples
    --------
    >>> text_value(float("nan")), text_value(float("inf")), text_value(0.12345)
    ('—', 'never', '0.123')
    """
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return MISSING
    if math.isinf(v):
        return NEVER if v > 0 else "-inf"
    return format(v * scale, fmt)


def write_csv(path, df) -> Path:
    """Write ``df`` as the CSV ``path``, atomically: NaN an empty field, floats round-trip."""
    from quadsmc.integrity import atomic_write

    return atomic_write(Path(path), lambda p: df.to_csv(p, index=False, float_format=_FLOAT))


def read_csv(path):
    """Read a CSV written by :func:`write_csv`, every float exactly as written."""
    import pandas as pd

    # pandas >= 3 parses floats exactly by default (and deprecates the option); older needs it.
    exact = {} if int(pd.__version__.split(".")[0]) >= 3 else {"float_precision": "round_trip"}
    return pd.read_csv(path, keep_default_na=False, na_values=[""], **exact)


def write_table(path, df) -> list[Path]:
    """Write ``df`` as ``path`` (``.csv``) and the same name with ``.parquet``, atomically.

    Returns both paths. NaN is an empty CSV field, +inf is ``inf``; floats round-trip.
    """
    from quadsmc.integrity import atomic_write

    csv = write_csv(Path(path).with_suffix(".csv"), df)
    parquet = csv.with_suffix(".parquet")
    atomic_write(parquet, lambda p: df.to_parquet(p, index=False, engine="pyarrow"))
    return [csv, parquet]


def read_table(path):
    """Read a table written by :func:`write_table` (the Parquet file if present, else the CSV)."""
    import pandas as pd

    path = Path(path)
    parquet = path.with_suffix(".parquet")
    if parquet.exists():
        return pd.read_parquet(parquet, engine="pyarrow")
    return read_csv(path.with_suffix(".csv"))
