"""Compares the statistics of runs of one study and seed at different time
steps with a fine reference run (the same variants): for every statistic
that `time_step = "auto"` judges, the difference to the reference as a
share of the reference's 95 % Monte Carlo half-width, and each run's time
step and integration seconds (from the files' metadata).

Half-widths: a share's from its Wilson columns (hi - lo)/2; a quantile's
from the distribution-free interval of the order statistics
(p*n -+ 1.96*sqrt(n*p*(1-p)) ranks) of the reference's variants.parquet;
fn_mean_mean's 1.96*fn_mean_sd/sqrt(n).

Usage: python3 tests/clients/step_accuracy.py REFERENCE_DIR RUN_DIR... [--max R]
With --max, exits 1 when a run's largest difference exceeds R half-widths.
"""

import math
import sys
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq

SHARES = ["p_loss", "p_over", "p_under"]
QUANTILES = {"fn_min_p01": ("fn_min", 0.01), "fn_max_p99": ("fn_max", 0.99)}
PART = ["p_part_loss", "p_part_over", "p_part_under", "p_scrap"]
Z = 1.959964


def meta(folder):
    m = pq.read_metadata(folder / "segments.parquet").metadata
    return {k.decode(): v.decode() for k, v in m.items()}


def quantile_half_width(values, p):
    v = np.sort(values)
    n = len(v)
    if n == 0:
        return 0.0
    spread = Z * math.sqrt(n * p * (1 - p))
    lo = int(max(0, math.floor(p * (n - 1) - spread)))
    hi = int(min(n - 1, math.ceil(p * (n - 1) + spread)))
    return 0.5 * (v[hi] - v[lo])


def reference_half_widths(folder):
    seg = pq.read_table(folder / "segments.parquet").to_pylist()
    var = pq.read_table(folder / "variants.parquet", columns=["segment", "failed", "fn_min", "fn_max"])
    ok = ~np.asarray(var.column("failed").to_numpy(zero_copy_only=False), dtype=bool)
    seg_col = var.column("segment").to_numpy()[ok]
    columns = {c: var.column(c).to_numpy(zero_copy_only=False)[ok] for c in ["fn_min", "fn_max"]}
    half = {}
    for row in seg:
        j = row["segment"]
        for s in SHARES:
            if row.get(s) is not None:
                half[(j, s)] = 0.5 * (row[s + "_hi"] - row[s + "_lo"])
        mask = seg_col == j
        for name, (column, p) in QUANTILES.items():
            half[(j, name)] = quantile_half_width(columns[column][mask].astype(float), p)
        n = row["n_variants"] - row["n_failed"]
        if row.get("fn_mean_sd") is not None and n > 0:
            half[(j, "fn_mean_mean")] = Z * row["fn_mean_sd"] / math.sqrt(n)
    part = pq.read_table(folder / "part.parquet").to_pylist()[0]
    for s in PART:
        if part.get(s) is not None:
            half[(None, s)] = 0.5 * (part[s + "_hi"] - part[s + "_lo"])
    return half


def values(folder):
    out = {}
    for row in pq.read_table(folder / "segments.parquet").to_pylist():
        j = row["segment"]
        for s in SHARES + list(QUANTILES) + ["fn_mean_mean"]:
            if row.get(s) is not None:
                out[(j, s)] = row[s]
    part = pq.read_table(folder / "part.parquet").to_pylist()[0]
    for s in PART:
        if part.get(s) is not None:
            out[(None, s)] = part[s]
    return out


def main():
    args = sys.argv[1:]
    limit = None
    if "--max" in args:
        i = args.index("--max")
        limit = float(args[i + 1])
        del args[i : i + 2]
    ref, runs = Path(args[0]), [Path(a) for a in args[1:]]
    names = {}
    for row in pq.read_table(ref / "segments.parquet").to_pylist():
        names[row["segment"]] = row["segment_name"]
    half = reference_half_widths(ref)
    want = values(ref)
    m = meta(ref)
    print(f"reference {ref}: dt {m['grindmc.time_step_s']} s, {m['grindmc.variants']} variants, "
          f"{float(m['grindmc.integration_seconds']):.1f} s of integration")
    failed = False
    for run in runs:
        got = values(run)
        m = meta(run)
        worst, where, over_01, over_02 = 0.0, "-", 0, 0
        for key, w in want.items():
            h = half.get(key, 0.0)
            d = abs(got[key] - w)
            r = 0.0 if d == 0 else (d / h if h > 0 else math.inf)
            over_01 += r > 0.1
            over_02 += r > 0.2
            if r > worst:
                label = "part" if key[0] is None else f"'{names[key[0]]}'"
                worst, where = r, f"{key[1]} of {label} ({got[key]:.6g} vs {w:.6g}, half-width {h:.3g})"
        print(f"{run}: dt {m['grindmc.time_step_s']} s ({m.get('grindmc.time_step_rule', 'fixed')}), "
              f"{float(m['grindmc.integration_seconds']):.1f} s of integration; {len(want)} statistics, "
              f"{over_01} above 0.1 and {over_02} above 0.2 half-widths; largest {worst:.3f}: {where}")
        if limit is not None and worst > limit:
            failed = True
    if failed:
        print(f"FAIL: a run differs from the reference by more than {limit} half-widths")
        sys.exit(1)


if __name__ == "__main__":
    main()
