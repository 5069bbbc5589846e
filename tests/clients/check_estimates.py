"""Reads a rare-event run of studies/validation/case5-rare-static.toml with
pyarrow and DuckDB: every column of estimates.parquet and
design_points.parquet is there, every share lies in its interval, the
closed-form p_under = Φ((13.0761/K − δ)/sd) (K from docs/model.md §12) is
inside the 95 % interval of a resolved estimate, the design point lies on
the placement's negative side, and the metadata names the estimator.

Usage: python3 tests/clients/check_estimates.py RESULTS_DIR ESTIMATOR
"""

import sys
from pathlib import Path

import duckdb
import pyarrow.parquet as pq
from scipy.stats import norm

ESTIMATES = [
    "segment", "share", "estimator", "estimate", "ci_lo", "ci_hi", "cov", "hits", "effective_hits",
    "status", "note", "target", "verdict", "method",
]
DESIGN_POINTS = ["segment", "share", "beta", "input", "unit", "normal", "value", "importance"]


def fail(message):
    print(f"FAIL: {message}")
    sys.exit(1)


def main():
    out, estimator = Path(sys.argv[1]), sys.argv[2]
    table = pq.read_table(out / "estimates.parquet")
    if table.column_names != ESTIMATES:
        fail(f"estimates.parquet columns {table.column_names}")
    meta = {k.decode(): v.decode() for k, v in (table.schema.metadata or {}).items()}
    if meta.get("grindmc.estimator") != estimator:
        fail(f"grindmc.estimator is {meta.get('grindmc.estimator')!r}, not {estimator!r}")
    rows = table.to_pylist()
    for r in rows:
        if not (0.0 <= r["ci_lo"] <= r["estimate"] <= r["ci_hi"] <= 1.0) and r["status"] != "bound":
            fail(f"share outside its interval: {r}")
        if r["status"] not in ("resolved", "bound", "untrusted"):
            fail(f"status {r['status']!r}")
        if r["estimator"] != estimator:
            fail(f"row estimator {r['estimator']!r}")
    k = 19.1422 / 3.0e-4
    exact = norm.cdf((13.0761 / k - 3.0e-4) / 2.0e-5)
    under = duckdb.sql(
        f"SELECT estimate, ci_lo, ci_hi, status, verdict FROM '{out}/estimates.parquet' "
        "WHERE segment = 'hold' AND share = 'p_under'"
    ).fetchall()
    if len(under) != 1:
        fail(f"{len(under)} p_under rows")
    estimate, lo, hi, status, verdict = under[0]
    if status != "resolved" or not (lo <= exact <= hi):
        fail(f"p_under {estimate} [{lo}, {hi}] ({status}) does not hold the closed form {exact}")
    if verdict != "pass":
        fail(f"the 10 ppm target should pass, not {verdict!r}")
    points = pq.read_table(out / "design_points.parquet")
    if points.column_names != DESIGN_POINTS:
        fail(f"design_points.parquet columns {points.column_names}")
    placement = duckdb.sql(
        f"SELECT normal, value, importance FROM '{out}/design_points.parquet' "
        "WHERE share = 'p_under' AND input = 'tolerances.placement'"
    ).fetchall()
    if len(placement) != 1 or placement[0][0] > -4.0 or placement[0][2] < 0.99:
        fail(f"the design point of p_under should lie at z ≈ −4.75 on the placement: {placement}")
    print(f"estimates: {len(rows)} shares, p_under {estimate:.3e} [{lo:.3e}, {hi:.3e}] holds {exact:.3e}")


if __name__ == "__main__":
    main()
