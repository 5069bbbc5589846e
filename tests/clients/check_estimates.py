"""Reads a rare-event run of studies/validation/case5-rare-static.toml with
pyarrow and DuckDB: every column of estimates.parquet and
design_points.parquet is there, every share lies in its interval, the
closed-form p_under = Φ((13.0761/K − δ)/sd) (K from docs/model.md §12) is
inside the 95 % interval of a resolved estimate, the design point lies on
the placement's negative side, the metadata names the estimator, the
far-tail quantiles of fn_min hold their closed form, and the per-variant
files give back the weighted estimate in DuckDB.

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
TAILS = ["segment", "quantile", "level", "value", "ci_lo", "ci_hi", "effective_draws", "status", "note"]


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
    check_tails(out, estimator, k)
    check_per_variant(out, estimator, estimate)
    print(f"estimates: {len(rows)} shares, p_under {estimate:.3e} [{lo:.3e}, {hi:.3e}] holds {exact:.3e}")


def check_tails(out, estimator, k):
    """force_tails.parquet: fn_min's lower quantiles K·(δ + sd·Φ⁻¹(p)) inside
    their intervals (importance sampling); no rows after subset simulation."""
    tails = pq.read_table(out / "force_tails.parquet")
    if tails.column_names != TAILS:
        fail(f"force_tails.parquet columns {tails.column_names}")
    rows = tails.to_pylist()
    if estimator == "subset":
        if rows:
            fail(f"subset simulation wrote {len(rows)} far-tail rows")
        return
    names = [r["quantile"] for r in rows]
    if names != ["fn_min_p01", "fn_min_p0001", "fn_min_p000001"]:
        fail(f"far-tail quantiles {names}")
    for r in rows:
        exact = k * (3.0e-4 + 2.0e-5 * norm.ppf(r["level"]))
        if r["status"] != "resolved" or not (r["ci_lo"] <= exact <= r["ci_hi"]):
            fail(f"{r['quantile']} {r['value']} [{r['ci_lo']}, {r['ci_hi']}] ({r['status']}) does not hold {exact}")


def check_per_variant(out, estimator, estimate):
    """samples.parquet's phase and log_weight with variants.parquet's fn_min
    give back p_under in DuckDB (importance sampling's estimate draws)."""
    samples = pq.read_table(out / "samples.parquet")
    if samples.column_names[-2:] != ["phase", "log_weight"]:
        fail(f"samples.parquet columns {samples.column_names}")
    if estimator == "subset":
        return
    (recomputed,) = duckdb.sql(f"""
        WITH s AS (SELECT variant, exp(log_weight) AS w FROM '{out}/samples.parquet' WHERE phase = 'estimate'),
             f AS (SELECT DISTINCT variant FROM '{out}/variants.parquet' WHERE segment = 0 AND fn_min < 13.0761)
        SELECT sum(CASE WHEN f.variant IS NULL THEN 0 ELSE w END) / count(*) FROM s LEFT JOIN f USING (variant)
    """).fetchall()[0]
    if abs(recomputed - estimate) > 1e-9 * estimate:
        fail(f"p_under from the per-variant files {recomputed} vs estimates.parquet {estimate}")


if __name__ == "__main__":
    main()
