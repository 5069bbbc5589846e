"""Reads a `grindmc compare` of a study's CPU and GPU runs (same seed) with
pyarrow and DuckDB: every column is there, both estimates are the two runs'
own values, and no statistic differs significantly (the engines agree far
inside the Monte Carlo error).

Usage: python3 tests/clients/check_compare.py COMPARE.parquet CPU_DIR GPU_DIR
"""

import sys
from pathlib import Path

import duckdb
import pyarrow.parquet as pq

COLUMNS = [
    "segment", "segment_name", "statistic", "a", "b", "difference", "difference_lo", "difference_hi",
    "p_value", "significant", "method",
]


def fail(message):
    print(f"FAIL: {message}")
    sys.exit(1)


def main():
    compare, cpu, gpu = Path(sys.argv[1]), Path(sys.argv[2]), Path(sys.argv[3])
    table = pq.read_table(compare)
    if table.column_names != COLUMNS:
        fail(f"compare.parquet columns {table.column_names}")
    meta = {k.decode(): v.decode() for k, v in pq.read_metadata(compare).metadata.items()}
    if str(cpu) not in meta.get("grindmc.compare_a", "") or str(gpu) not in meta.get("grindmc.compare_b", ""):
        fail(f"metadata names the wrong runs: {meta}")
    checks = 2
    for run, side in [(cpu, "a"), (gpu, "b")]:
        segments = {r["segment"]: r for r in pq.read_table(run / "segments.parquet").to_pylist()}
        for r in table.to_pylist():
            if r["statistic"] == "p_loss":
                if abs(r[side] - segments[r["segment"]]["p_loss"]) > 1e-12:
                    fail(f"{r['segment_name']}: {side} = {r[side]}, the run has {segments[r['segment']]['p_loss']}")
                checks += 1
    con = duckdb.connect()
    significant, rows, contact = con.execute(f"""
        SELECT count(*) FILTER (WHERE significant), count(*),
               count(*) FILTER (WHERE statistic = 'p_loss')
        FROM read_parquet('{compare}')
    """).fetchone()
    if significant:
        fail(f"{significant} of {rows} statistics differ significantly between the CPU and GPU runs")
    if contact == 0 or rows == 0:
        fail("no p_loss rows compared")
    print(f"{checks + 1} passed, 0 failed: {rows} statistics compared, none significant")


if __name__ == "__main__":
    main()
