"""Tables beside each other as CSV and Parquet; one spelling of a missing value per format."""

import importlib.util
import math
from pathlib import Path

import numpy as np
import pandas as pd

from quadsmc.table_files import MISSING, NEVER, read_table, text_value, write_table


def test_csv_and_parquet_hold_the_same_table_with_dtypes(tmp_path):
    df = pd.DataFrame({"run": np.arange(3, dtype=np.int64), "metric": ["a", "b", "c"],
                       "value": [0.1, math.nan, math.inf]})
    csv, pq = write_table(tmp_path / "t.csv", df)
    assert csv.read_text().splitlines()[2] == "1,b,"  # NaN: an empty CSV field
    assert csv.read_text().splitlines()[3] == "2,c,inf"
    back = pd.read_parquet(pq)
    assert back["run"].dtype == np.int64 and back["value"].dtype == np.float64
    np.testing.assert_array_equal(back["value"].to_numpy(), df["value"].to_numpy())
    pq.unlink()
    np.testing.assert_array_equal(read_table(csv)["value"].to_numpy(), df["value"].to_numpy())


def test_text_spelling():
    assert text_value(math.nan) == MISSING == "—"
    assert text_value(None) == MISSING
    assert text_value(math.inf) == NEVER == "never"
    assert text_value(0.25, ".1f", 100.0) == "25.0"


def test_benchmark_lines_become_rows():
    path = Path(__file__).resolve().parents[1] / "benchmarks" / "run.py"
    spec = importlib.util.spec_from_file_location("bench_run", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    rows = mod.figures_table("plant", "# a comment: 3\nbatch 1000 shape=(1, 2): 9.5e5 vehicle-steps/s\n"
                                      "plant.wall: 1.5 s\nnot a figure")
    assert rows == [{"benchmark": "plant", "name": "batch 1000 shape=(1, 2)", "value": 9.5e5,
                     "unit": "vehicle-steps/s"},
                    {"benchmark": "plant", "name": "plant.wall", "value": 1.5, "unit": "s"}]
