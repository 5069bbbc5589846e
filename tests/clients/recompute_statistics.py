"""Recomputes every statistic grindmc publishes from its own per-variant rows,
with NumPy and SciPy as the independent reference, and compares two runs of
the same study and seed made by different engines.

Usage:
  python3 tests/clients/recompute_statistics.py RESULTS_DIR [OTHER_RESULTS_DIR]

* The metrics variants.parquet leaves out (its grindmc.derived_metrics),
  derived per row as docs/output.md states: fn_mean = impulse / duration, removal
  = (preston * belt_speed) * impulse with each factor from samples.parquet
  where sampled, else from the study the results embed.
* segments.parquet: every column from variants.parquet: p_loss, p_over and
  p_under with their Wilson 95 % bounds (z = 1.959964, checked against SciPy), every quantile
  (numpy.quantile, linear), means and sample standard deviations (ddof 1),
  loss_time_mean, longest_loss_p95, the force extremes, removal.
* part.parquet: every column from variants.parquet and the limits and
  contact flags of segments.parquet (a variant is one part).
* sensitivity.parquet: scipy.stats.spearmanr of every sampled input with
  lost, loss_time, fn_min and fn_max per segment and with the part's lost
  and scrap (failed variants left out), rho and p-value, and the
  first-order index with its interval recomputed with NumPy.
* With OTHER_RESULTS_DIR (the same study and seed, another engine): every
  segment's p_loss lies inside the other run's Wilson interval and the force
  quantiles agree within 1e-3 of the segment's force scale.
"""

import math
import sys
import tomllib
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
from scipy import stats

# The documented z of grindmc's Wilson intervals (docs/model.md §10):
# the 97.5 % normal quantile rounded to 1.959964, checked against SciPy's.
Z = 1.959964
assert abs(Z - stats.norm.ppf(0.975)) < 1e-6


def fail(message):
    print(f"FAIL: {message}")
    sys.exit(1)


def close(a, b, rel=1e-9, abs_=1e-12):
    if a is None or b is None:
        return a is None and b is None
    if isinstance(a, str) or isinstance(b, str):
        return a == b
    return abs(a - b) <= max(abs_, rel * max(abs(a), abs(b)))


def wilson(k, n):
    if n == 0:
        return None, None
    p = k / n
    centre = (p + Z * Z / (2 * n)) / (1 + Z * Z / n)
    half = Z * math.sqrt(p * (1 - p) / n + Z * Z / (4 * n * n)) / (1 + Z * Z / n)
    return max(0.0, centre - half), min(1.0, centre + half)


def verdict(lo, hi, target):
    """pass when the interval lies at or below the target, fail above it."""
    if target is None or lo is None:
        return None
    return "pass" if hi <= target else ("fail" if lo > target else "undecided")


def column(table, name):
    return table.column(name).to_pylist()


def expected_segment(rows, limit, min_limit, band=(None, None)):
    """The statistics of one segment from its rows (dicts of variants.parquet)."""
    ok = [r for r in rows if not r["failed"]]
    n = len(ok)
    out = {"n_variants": len(rows), "n_failed": len(rows) - n, "fn_max_limit": limit, "fn_min_limit": min_limit}
    out["band_min"], out["band_max"] = band
    if n == 0:
        return out
    arr = lambda key: np.array([r[key] for r in ok], dtype=float)
    fn_min, fn_max = arr("fn_min"), arr("fn_max")
    lost = sum(1 for r in ok if r["lost"])
    out["p_loss"] = lost / n
    out["p_loss_lo"], out["p_loss_hi"] = wilson(lost, n)
    out["loss_time_mean"] = float(np.mean(arr("loss_time")))
    out["longest_loss_p95"] = float(np.quantile(arr("longest_loss"), 0.95))
    out["fn_min"], out["fn_max"] = float(fn_min.min()), float(fn_max.max())
    for q, key in [(0.01, "fn_min_p01"), (0.05, "fn_min_p05"), (0.5, "fn_min_p50")]:
        out[key] = float(np.quantile(fn_min, q))
    for q, key in [(0.5, "fn_max_p50"), (0.95, "fn_max_p95"), (0.99, "fn_max_p99")]:
        out[key] = float(np.quantile(fn_max, q))
    for key in ["fn_mean", "impulse"]:
        values = arr(key)
        out[f"{key}_mean"] = float(np.mean(values))
        out[f"{key}_sd"] = float(np.std(values, ddof=1)) if n > 1 else None
    if ok[0]["removal"] is not None:
        removal = arr("removal")
        out["removal_mean"] = float(np.mean(removal))
        out["removal_sd"] = float(np.std(removal, ddof=1)) if n > 1 else None
    if limit is not None:
        over = int(np.sum(fn_max > limit))
        out["p_over"] = over / n
        out["p_over_lo"], out["p_over_hi"] = wilson(over, n)
    if min_limit is not None:
        under = int(np.sum(fn_min < min_limit))
        out["p_under"] = under / n
        out["p_under_lo"], out["p_under_hi"] = wilson(under, n)
    if band[0] is not None:
        # The finished surface (docs/model.md §16): the extremes over the segment's stations.
        error_min, error_max = arr("error_min"), arr("error_max")
        out["error_min_p01"], out["error_min_p50"] = (float(np.quantile(error_min, q)) for q in (0.01, 0.5))
        out["error_max_p50"], out["error_max_p99"] = (float(np.quantile(error_max, q)) for q in (0.5, 0.99))
        for share, k in [("p_below", int(np.sum(error_min < band[0]))), ("p_above", int(np.sum(error_max > band[1])))]:
            out[share] = k / n
            out[f"{share}_lo"], out[f"{share}_hi"] = wilson(k, n)
    return out


def out_of_band(s, r):
    """A row's finished surface out of its segment's band."""
    if s.get("band_min") is None:
        return False
    return r["error_min"] < s["band_min"] or r["error_max"] > s["band_max"]


def machine_factor(study, samples, key):
    """One factor of the Preston rate per variant: the samples.parquet
    column `machine.<key>` where sampled, else the study's fixed value (SI,
    as the study file states it); None where the study has none."""
    column_name = f"machine.{key}"
    if column_name in samples.column_names:
        return dict(zip(column(samples, "variant"), column(samples, column_name)))
    value = study.get("machine", {}).get(key)
    if value is None:
        return None
    if not isinstance(value, (int, float)):
        fail(f"machine.{key} = {value!r}: neither sampled nor a number")
    return float(value)


def with_derived_metrics(out, segments, variants):
    """fn_mean and removal added to each row of variants.parquet."""
    meta = pq.read_table(out / "variants.parquet").schema.metadata or {}
    study = tomllib.loads(meta[b"grindmc.study_toml"].decode())
    samples = pq.read_table(out / "samples.parquet")
    duration = {r["segment"]: r["duration"] for r in segments.to_pylist()}
    kp, belt = machine_factor(study, samples, "preston"), machine_factor(study, samples, "belt_speed")
    at = lambda factor, v: factor[v] if isinstance(factor, dict) else factor
    for r in variants:
        impulse = r["impulse"]
        r["fn_mean"] = None if impulse is None else impulse / duration[r["segment"]]
        if impulse is None or kp is None or belt is None:
            r["removal"] = None
        else:
            r["removal"] = (at(kp, r["variant"]) * at(belt, r["variant"])) * impulse
    return variants


def check_segments(out):
    segments = pq.read_table(out / "segments.parquet")
    variants = with_derived_metrics(out, segments, pq.read_table(out / "variants.parquet").to_pylist())
    by_segment = {}
    for r in variants:
        by_segment.setdefault(r["segment"], []).append(r)
    checks = 0
    for row in segments.to_pylist():
        j = row["segment"]
        want = expected_segment(by_segment[j], row["fn_max_limit"], row["fn_min_limit"], (row["band_min"], row["band_max"]))
        for share in ["p_loss", "p_over", "p_under"]:
            want[f"target_{share}"] = row[f"target_{share}"]
            want[f"verdict_{share}"] = verdict(want.get(f"{share}_lo"), want.get(f"{share}_hi"), row[f"target_{share}"])
        for key, value in row.items():
            if key in ("segment", "segment_name", "expect_contact", "duration"):
                continue
            expected = want.get(key)
            # Quantiles and sums: NumPy's summation order differs from grindmc's.
            if not close(value, expected, rel=1e-9, abs_=1e-12 * max(1.0, abs(want.get("fn_max") or 1.0))):
                fail(f"{out}: segment {j}: {key} = {value}, recomputed {expected}")
            checks += 1
    return checks


def expected_part(segments, variants):
    """part.parquet from the rows: a part is scrap when it loses contact on a
    contact segment, exceeds fn_max_limit or falls below fn_min_limit on a
    segment that has one."""
    seg = {r["segment"]: r for r in segments}
    parts = {}
    for r in variants:
        p = parts.setdefault(r["variant"], {"failed": False, "loss": False, "over": False, "under": False, "band": False})
        if r["failed"]:
            p["failed"] = True
            continue
        s = seg[r["segment"]]
        p["loss"] |= s["expect_contact"] and r["lost"]
        p["over"] |= s["fn_max_limit"] is not None and r["fn_max"] > s["fn_max_limit"]
        p["under"] |= s["fn_min_limit"] is not None and r["fn_min"] < s["fn_min_limit"]
        p["band"] |= out_of_band(s, r)
    ok = [p for p in parts.values() if not p["failed"]]
    n = len(ok)
    applies = {
        "p_part_loss": any(s["expect_contact"] for s in segments),
        "p_part_over": any(s["fn_max_limit"] is not None for s in segments),
        "p_part_under": any(s["fn_min_limit"] is not None for s in segments),
        "p_part_band": any(s.get("band_min") is not None for s in segments),
    }
    applies["p_scrap"] = any(applies.values())
    counts = {
        "p_part_loss": sum(p["loss"] for p in ok),
        "p_part_over": sum(p["over"] for p in ok),
        "p_part_under": sum(p["under"] for p in ok),
        "p_part_band": sum(p["band"] for p in ok),
        "p_scrap": sum(p["loss"] or p["over"] or p["under"] or p["band"] for p in ok),
    }
    out = {"n_variants": len(parts), "n_failed": len(parts) - n}
    for name, k in counts.items():
        if applies[name] and n > 0:
            out[name] = k / n
            out[f"{name}_lo"], out[f"{name}_hi"] = wilson(k, n)
    return out


def check_part(out):
    segments = pq.read_table(out / "segments.parquet").to_pylist()
    variants = pq.read_table(out / "variants.parquet").to_pylist()
    part = pq.read_table(out / "part.parquet").to_pylist()
    if len(part) != 1:
        fail(f"{out}: part.parquet has {len(part)} rows, not one")
    want = expected_part(segments, variants)
    want["target_scrap"] = part[0]["target_scrap"]
    want["verdict_scrap"] = verdict(want.get("p_scrap_lo"), want.get("p_scrap_hi"), part[0]["target_scrap"])
    want["target_band"] = part[0]["target_band"]
    want["verdict_band"] = verdict(want.get("p_part_band_lo"), want.get("p_part_band_hi"), part[0]["target_band"])
    checks = 0
    for key, value in part[0].items():
        if not close(value, want.get(key)):
            fail(f"{out}: part.parquet {key} = {value}, recomputed {want.get(key)}")
        checks += 1
    return checks


def first_order(x, y, groups=20):
    """The first-order index as docs/model.md §10 defines it: ω² of y over
    ceil(√n) (at most 200) equal-count bins of x's mid-ranks, and the 95 %
    delete-a-group jackknife interval over groups i mod 20."""
    n = len(y)
    if n < 100:
        return None
    bins = min(200, max(2, math.ceil(math.sqrt(n))))
    r = stats.rankdata(x)
    b = np.minimum(((r - 1.0) * bins / n).astype(int), bins - 1)
    yc = y - y.mean()
    g = np.arange(n) % groups

    def omega(mask):
        yy, bb = yc[mask], b[mask]
        cnt = np.bincount(bb, minlength=bins).astype(float)
        s1 = np.bincount(bb, weights=yy, minlength=bins)
        occupied = cnt > 0
        m, nn, total = occupied.sum(), cnt.sum(), s1.sum()
        sst = float(np.sum(yy * yy) - total * total / nn)
        ssb = float(np.sum(s1[occupied] ** 2 / cnt[occupied]) - total * total / nn)
        if not sst > 1e-9 * float(np.sum(yy * yy)) or nn <= m:
            return None
        msw = max(sst - ssb, 0.0) / (nn - m)
        return (ssb - (m - 1) * msw) / (sst + msw)

    index = omega(np.ones(n, dtype=bool))
    if index is None:
        return None
    leave = [omega(g != k) for k in range(groups)]
    if any(v is None for v in leave):
        return None
    leave = np.array(leave)
    half = Z * math.sqrt((groups - 1) / groups * np.sum((leave - leave.mean()) ** 2))
    return index, index - half, index + half


def part_outcomes(segments, variants):
    """Per variant (by index): failed, lost on a contact segment, scrap."""
    seg = {r["segment"]: r for r in segments}
    parts = {}
    for r in variants:
        p = parts.setdefault(r["variant"], {"failed": False, "lost": False, "scrap": False})
        if r["failed"]:
            p["failed"] = True
            continue
        s = seg[r["segment"]]
        lost = s["expect_contact"] and r["lost"]
        over = s["fn_max_limit"] is not None and r["fn_max"] > s["fn_max_limit"]
        under = s["fn_min_limit"] is not None and r["fn_min"] < s["fn_min_limit"]
        p["lost"] |= lost
        p["scrap"] |= lost or over or under or out_of_band(s, r)
    return parts


def check_sensitivity(out):
    sens = pq.read_table(out / "sensitivity.parquet").to_pylist()
    samples = pq.read_table(out / "samples.parquet")
    inputs = {name: np.array(column(samples, name), dtype=float) for name in samples.column_names[1:]}
    order = column(samples, "variant")
    variants = pq.read_table(out / "variants.parquet").to_pylist()
    segments = pq.read_table(out / "segments.parquet").to_pylist()
    outcome = {}
    for r in variants:
        outcome[(r["segment"], r["variant"])] = r
    for v, p in part_outcomes(segments, variants).items():
        outcome[(None, v)] = p
    checks = 0
    for s in sens:
        if (s["segment"] is None) != (s["segment_name"] == "part"):
            fail(f"{out}: sensitivity row of segment {s['segment']} named {s['segment_name']}")
        rows = [outcome[(s["segment"], v)] for v in order]
        keep = [i for i, r in enumerate(rows) if not r["failed"]]
        y = np.array([float(rows[i][s["outcome"]]) for i in keep])
        x = inputs[s["input"]][keep]
        if s["n"] != len(keep):
            fail(f"{out}: sensitivity n {s['n']} vs {len(keep)} variants kept")
        if np.ptp(x) == 0 or np.ptp(y) == 0:
            if s["rho"] is not None or s["first_order"] is not None:
                fail(f"{out}: {s['input']} vs {s['outcome']} on segment {s['segment']}: rho of a constant")
            continue
        rho, p = stats.spearmanr(x, y)
        if not close(s["rho"], float(rho), rel=1e-9, abs_=1e-12):
            fail(f"{out}: segment {s['segment']} {s['input']} vs {s['outcome']}: rho {s['rho']}, SciPy {rho}")
        if not close(s["p_value"], float(p), rel=1e-6, abs_=1e-12):
            fail(f"{out}: segment {s['segment']} {s['input']} vs {s['outcome']}: p {s['p_value']}, SciPy {p}")
        if s["significant"] != (float(p) < 0.05) and abs(float(p) - 0.05) > 1e-9:
            fail(f"{out}: significance of {s['input']} vs {s['outcome']}")
        want = first_order(x, y)
        got = None if s["first_order"] is None else (s["first_order"], s["first_order_lo"], s["first_order_hi"])
        if (want is None) != (got is None) or (
            want is not None and not all(close(a, b, rel=1e-6, abs_=1e-9) for a, b in zip(got, want))
        ):
            fail(f"{out}: segment {s['segment']} {s['input']} vs {s['outcome']}: first order {got}, NumPy {want}")
        checks += 2
    return checks


def compare_runs(a, b):
    sa = pq.read_table(a / "segments.parquet").to_pylist()
    sb = pq.read_table(b / "segments.parquet").to_pylist()
    checks = 0
    for x, y in zip(sa, sb):
        j = x["segment"]
        if x["n_variants"] != y["n_variants"]:
            fail(f"segment {j}: {x['n_variants']} vs {y['n_variants']} variants")
        for p, lo, hi in [(x["p_loss"], y["p_loss_lo"], y["p_loss_hi"]), (y["p_loss"], x["p_loss_lo"], x["p_loss_hi"])]:
            if not lo - 1e-12 <= p <= hi + 1e-12:
                fail(f"segment {j}: p_loss {p} outside the other engine's interval [{lo}, {hi}]")
        scale = max(1.0, abs(x["fn_max"]))
        for key in ["fn_min_p01", "fn_min_p05", "fn_min_p50", "fn_max_p50", "fn_max_p95", "fn_max_p99",
                    "fn_mean_mean"]:
            if abs(x[key] - y[key]) > 1e-3 * scale:
                fail(f"segment {j}: {key} {x[key]} vs {y[key]} between the engines")
        checks += 1
    pa = pq.read_table(a / "part.parquet").to_pylist()[0]
    pb = pq.read_table(b / "part.parquet").to_pylist()[0]
    for name in ["p_part_loss", "p_part_over", "p_part_under", "p_part_band", "p_scrap"]:
        if (pa[name] is None) != (pb[name] is None):
            fail(f"part: {name} defined in one run only")
        if pa[name] is None:
            continue
        for p, lo, hi in [(pa[name], pb[f"{name}_lo"], pb[f"{name}_hi"]), (pb[name], pa[f"{name}_lo"], pa[f"{name}_hi"])]:
            if not lo - 1e-12 <= p <= hi + 1e-12:
                fail(f"part: {name} {p} outside the other engine's interval [{lo}, {hi}]")
        checks += 1
    return checks


def main():
    out = Path(sys.argv[1])
    checks = check_segments(out) + check_part(out) + check_sensitivity(out)
    if len(sys.argv) > 2:
        checks += compare_runs(out, Path(sys.argv[2]))
    print(f"{out}: {checks} statistics recomputed and agreeing")


if __name__ == "__main__":
    main()
