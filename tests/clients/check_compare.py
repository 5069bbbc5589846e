"""Reads a `grindmc compare` of a study's CPU and GPU runs (same seed) with
pyarrow and DuckDB, and recomputes it independently: every column is there,
both estimates are the two runs' own values (none a bound), every share's difference,
Newcombe interval, z-test p-value and significance follow from the runs'
counts (SciPy), every row's `better_when` and `change` follow from the
statistic, the segment's kind and the difference, and no statistic differs
significantly (the engines agree far inside the Monte Carlo error).

Usage: python3 tests/clients/check_compare.py COMPARE.parquet CPU_DIR GPU_DIR
"""

import math
import sys
from pathlib import Path

import duckdb
import pyarrow.parquet as pq
from scipy.stats import norm

COLUMNS = [
    "segment", "segment_name", "statistic", "a", "b", "difference", "difference_lo", "difference_hi",
    "p_value", "significant", "better_when", "change", "method", "a_below", "b_below",
]
Z = norm.ppf(0.975)


def fail(message):
    print(f"FAIL: {message}")
    sys.exit(1)


def wilson(k, n):
    p = k / n
    centre = (p + Z * Z / (2 * n)) / (1 + Z * Z / n)
    half = Z / (1 + Z * Z / n) * math.sqrt(p * (1 - p) / n + Z * Z / (4 * n * n))
    return centre - half, centre + half


def share_difference(ka, na, kb, nb):
    """Newcombe's hybrid score interval (his method 10) and the pooled z-test."""
    (la, ua), (lb, ub) = wilson(ka, na), wilson(kb, nb)
    pa, pb = ka / na, kb / nb
    d = pb - pa
    lo = d - math.sqrt((pb - lb) ** 2 + (ua - pa) ** 2)
    hi = d + math.sqrt((ub - pb) ** 2 + (pa - la) ** 2)
    pooled = (ka + kb) / (na + nb)
    se = math.sqrt(pooled * (1 - pooled) * (1 / na + 1 / nb))
    p_value = 2 * norm.sf(abs(d) / se) if se > 0 else 1.0
    return d, lo, hi, p_value


def better_when(statistic, contact):
    if statistic == "fn_min_p01":
        return "higher" if contact else "neither"
    if statistic == "p_loss" and not contact:
        return "neither"
    return "lower"


def change(row):
    side = row["better_when"]
    if side == "neither":
        return "not_judged"
    if not row["significant"] or row["difference"] == 0:
        return "unchanged"
    fell = row["difference"] < 0
    return "better" if fell == (side == "lower") else "worse"


def check_share(r, a_run, b_run):
    (pa, na), (pb, nb) = a_run, b_run
    ka, kb = round(pa * na), round(pb * nb)
    d, lo, hi, p_value = share_difference(ka, na, kb, nb)
    for name, want in [("difference", d), ("difference_lo", lo), ("difference_hi", hi), ("p_value", p_value)]:
        if abs(r[name] - want) > 1e-9:
            fail(f"{r['segment_name']} {r['statistic']}: {name} = {r[name]}, recomputed {want}")
    if r["significant"] != (p_value < 0.05):
        fail(f"{r['segment_name']} {r['statistic']}: significant = {r['significant']} at p = {p_value}")


def main():
    compare, cpu, gpu = Path(sys.argv[1]), Path(sys.argv[2]), Path(sys.argv[3])
    table = pq.read_table(compare)
    if table.column_names != COLUMNS:
        fail(f"compare.parquet columns {table.column_names}")
    meta = {k.decode(): v.decode() for k, v in pq.read_metadata(compare).metadata.items()}
    if str(cpu) not in meta.get("grindmc.compare_a", "") or str(gpu) not in meta.get("grindmc.compare_b", ""):
        fail(f"metadata names the wrong runs: {meta}")
    runs = []
    for run in (cpu, gpu):
        segments = {r["segment"]: r for r in pq.read_table(run / "segments.parquet").to_pylist()}
        part = pq.read_table(run / "part.parquet").to_pylist()[0]
        runs.append((segments, part))
    rows = table.to_pylist()
    if rows and rows[0]["segment_name"] != "part":
        fail("the part's rows do not come first")
    checks = 0
    for r in rows:
        if r["segment"] is None:
            sources = [(part[r["statistic"]], part["n_variants"] - part["n_failed"]) for _, part in runs]
            contact = True
        else:
            sources = [(seg[r["segment"]][r["statistic"]], seg[r["segment"]]["n_variants"] - seg[r["segment"]]["n_failed"]) for seg, _ in runs]
            contact = runs[0][0][r["segment"]]["expect_contact"]
        for side, (value, _) in zip("ab", sources):
            if value is None or abs(r[side] - value) > 1e-9 * max(1.0, abs(value)):
                fail(f"{r['segment_name']} {r['statistic']}: {side} = {r[side]}, the run has {value}")
        if r["a_below"] is not None or r["b_below"] is not None:
            fail(f"{r['segment_name']} {r['statistic']}: a bound in a plain run's comparison")
        if r["statistic"].startswith("p_"):
            check_share(r, *sources)
        if r["better_when"] != better_when(r["statistic"], contact):
            fail(f"{r['segment_name']} {r['statistic']}: better_when {r['better_when']}")
        if r["change"] != change(r):
            fail(f"{r['segment_name']} {r['statistic']}: change {r['change']}, recomputed {change(r)}")
        checks += 1
    con = duckdb.connect()
    significant, count, contact = con.execute(f"""
        SELECT count(*) FILTER (WHERE significant), count(*),
               count(*) FILTER (WHERE statistic = 'p_loss')
        FROM read_parquet('{compare}')
    """).fetchone()
    if significant:
        fail(f"{significant} of {count} statistics differ significantly between the CPU and GPU runs")
    if contact == 0 or count == 0:
        fail("no p_loss rows compared")
    print(f"{checks + 2} passed, 0 failed: {count} statistics compared and recomputed, none significant")


if __name__ == "__main__":
    main()
