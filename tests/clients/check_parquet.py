"""Reads grindmc's Parquet output with real clients (pyarrow, DuckDB) and
checks the schema, the units and that the tables agree with each other.

Usage: python3 tests/clients/check_parquet.py RESULTS_DIR STUDY_FILE
"""

import hashlib
import sys
from pathlib import Path

import duckdb
import pyarrow.parquet as pq

SEGMENT_COLUMNS = [
    "segment", "segment_name", "expect_contact", "duration", "n_variants", "n_failed", "p_loss", "p_loss_lo",
    "p_loss_hi", "loss_time_mean", "longest_loss_p95", "fn_min", "fn_max", "fn_min_p01", "fn_min_p05",
    "fn_min_p50", "fn_max_p50", "fn_max_p95", "fn_max_p99", "fn_mean_mean", "fn_mean_sd", "impulse_mean",
    "impulse_sd", "removal_mean", "removal_sd", "fn_max_limit", "p_over", "p_over_lo", "p_over_hi",
    "fn_min_limit", "p_under", "p_under_lo", "p_under_hi",
    "band_min", "band_max", "error_min_p01", "error_min_p50", "error_max_p50", "error_max_p99",
    "p_below", "p_below_lo", "p_below_hi", "p_above", "p_above_lo", "p_above_hi",
    "target_p_loss", "verdict_p_loss", "target_p_over", "verdict_p_over", "target_p_under", "verdict_p_under",
]
PART_COLUMNS = ["n_variants", "n_failed"] + [
    f"{name}{end}" for name in ["p_part_loss", "p_part_over", "p_part_under", "p_part_band", "p_scrap"]
    for end in ["", "_lo", "_hi"]
] + ["target_scrap", "verdict_scrap", "target_band", "verdict_band"]
VARIANT_COLUMNS = [
    "variant", "segment", "failed", "lost", "loss_time", "longest_loss", "first_loss", "fn_min", "fn_max",
    "fn_rms", "impulse", "error_min", "error_max", "failure", "failure_time",
]
# Left out of variants.parquet, derivable exactly (docs/output.md, "variants.parquet").
DERIVED_METRICS = ["fn_mean", "ft_max", "removal"]


def fail(message):
    print(f"FAIL: {message}")
    sys.exit(1)


def close(a, b, tol=1e-9):
    return abs(a - b) <= tol * max(1.0, abs(a), abs(b))


def main():
    out, study = Path(sys.argv[1]), Path(sys.argv[2])
    checks = 0

    segments = pq.read_table(out / "segments.parquet")
    variants = pq.read_table(out / "variants.parquet")
    samples = pq.read_table(out / "samples.parquet")
    if segments.column_names != SEGMENT_COLUMNS:
        fail(f"segments.parquet columns {segments.column_names}")
    if variants.column_names != VARIANT_COLUMNS:
        fail(f"variants.parquet columns {variants.column_names}")
    if samples.column_names[0] != "variant" or len(samples.column_names) < 2:
        fail(f"samples.parquet columns {samples.column_names}")
    checks += 3

    meta = {k.decode(): v.decode() for k, v in pq.read_metadata(out / "segments.parquet").metadata.items()}
    digest = hashlib.sha256(study.read_bytes()).hexdigest()
    if meta.get("grindmc.study_sha256") != digest:
        fail(f"study hash {meta.get('grindmc.study_sha256')} != {digest}")
    n = int(meta["grindmc.variants"])
    if samples.num_rows != n or variants.num_rows != n * segments.num_rows:
        fail("row counts do not match the variant count")
    for key in ["grindmc.version", "grindmc.seed", "grindmc.backend", "grindmc.time_step_s",
                "grindmc.steps_per_variant", "grindmc.integration_seconds"]:
        if key not in meta:
            fail(f"metadata {key} missing")
    checks += 3

    # The same keys in the Arrow schema that read_table returns (not only the
    # footer), and the embedded study text is the study file.
    for name in ["segments", "part", "variants", "samples", "sensitivity"]:
        schema_meta = pq.read_table(out / f"{name}.parquet").schema.metadata or {}
        if schema_meta.get(b"grindmc.seed", b"").decode() != meta["grindmc.seed"]:
            fail(f"{name}.parquet: read_table's schema has no grindmc.seed")
        if schema_meta.get(b"grindmc.study_toml", b"") != study.read_bytes():
            fail(f"{name}.parquet: grindmc.study_toml is not the study file")
        if schema_meta.get(b"grindmc.schema_version") != b"3":
            fail(f"{name}.parquet: grindmc.schema_version {schema_meta.get(b'grindmc.schema_version')}")
    checks += 3
    derived = (variants.schema.metadata or {}).get(b"grindmc.derived_metrics", b"").decode()
    if [line.split(" = ")[0] for line in derived.splitlines()] != DERIVED_METRICS:
        fail(f"variants.parquet: grindmc.derived_metrics {derived!r}")
    checks += 1

    units = {f.name: (f.metadata or {}).get(b"unit", b"").decode() for f in segments.schema}
    if units["fn_max_p99"] != "N" or units["loss_time_mean"] != "s" or units["removal_mean"] != "m^3":
        fail(f"units {units}")
    for f in samples.schema:
        if f.name != "variant" and not (f.metadata or {}).get(b"unit"):
            fail(f"samples column {f.name} has no unit")
    checks += 2

    con = duckdb.connect()
    con.execute(f"CREATE VIEW seg AS SELECT * FROM read_parquet('{out / 'segments.parquet'}')")
    con.execute(f"CREATE VIEW var AS SELECT * FROM read_parquet('{out / 'variants.parquet'}')")
    con.execute(f"CREATE VIEW smp AS SELECT * FROM read_parquet('{out / 'samples.parquet'}')")
    rows = con.execute("""
        SELECT s.segment, s.p_loss, v.share, s.fn_min_p01, v.q01, s.fn_max_p99, v.q99, s.fn_min, v.mn,
               s.fn_mean_mean, v.mean_impulse / s.duration, s.impulse_sd, v.sd_impulse, s.n_failed, v.failed
        FROM seg s JOIN (
            SELECT segment,
                   avg(CASE WHEN lost THEN 1.0 ELSE 0.0 END) FILTER (WHERE NOT failed) AS share,
                   quantile_cont(fn_min, 0.01) FILTER (WHERE NOT failed) AS q01,
                   quantile_cont(fn_max, 0.99) FILTER (WHERE NOT failed) AS q99,
                   min(fn_min) AS mn,
                   avg(impulse) FILTER (WHERE NOT failed) AS mean_impulse,
                   stddev_samp(impulse) AS sd_impulse,
                   count(*) FILTER (WHERE failed) AS failed
            FROM var GROUP BY segment) v USING (segment)
        ORDER BY segment
    """).fetchall()
    if len(rows) != segments.num_rows:
        fail("DuckDB join lost segments")
    for r in rows:
        seg = r[0]
        for name, a, b in [("p_loss", r[1], r[2]), ("fn_min_p01", r[3], r[4]), ("fn_max_p99", r[5], r[6]),
                           ("fn_min", r[7], r[8]), ("fn_mean_mean", r[9], r[10]), ("impulse_sd", r[11], r[12])]:
            if not close(a, b):
                fail(f"segment {seg}: {name} {a} in segments.parquet but {b} from variants.parquet")
            checks += 1
        if r[13] != r[14]:
            fail(f"segment {seg}: n_failed {r[13]} vs {r[14]}")
    # p_over is the share of fn_max above the segment's limit.
    over = con.execute("""
        SELECT s.segment, s.p_over, avg(CASE WHEN v.fn_max > s.fn_max_limit THEN 1.0 ELSE 0.0 END)
        FROM seg s JOIN var v USING (segment)
        WHERE s.fn_max_limit IS NOT NULL AND NOT v.failed GROUP BY s.segment, s.p_over
    """).fetchall()
    for seg, p_over, share in over:
        if not close(p_over, share):
            fail(f"segment {seg}: p_over {p_over} but {share} of fn_max exceed the limit")
        checks += 1
    # p_under is the share of fn_min below the segment's lower limit.
    under = con.execute("""
        SELECT s.segment, s.p_under, avg(CASE WHEN v.fn_min < s.fn_min_limit THEN 1.0 ELSE 0.0 END)
        FROM seg s JOIN var v USING (segment)
        WHERE s.fn_min_limit IS NOT NULL AND NOT v.failed GROUP BY s.segment, s.p_under
    """).fetchall()
    for seg, p_under, share in under:
        if not close(p_under, share):
            fail(f"segment {seg}: p_under {p_under} but {share} of fn_min fall below the limit")
        checks += 1
    # The part in SQL: a variant is scrap when any segment loses contact
    # (contact segments), exceeds fn_max_limit, falls below fn_min_limit or
    # has its finished surface out of the band (docs/model.md §16).
    part = pq.read_table(out / "part.parquet")
    if part.column_names != PART_COLUMNS or part.num_rows != 1:
        fail(f"part.parquet columns {part.column_names}, {part.num_rows} rows")
    con.execute(f"CREATE VIEW part AS SELECT * FROM read_parquet('{out / 'part.parquet'}')")
    got = con.execute("SELECT n_variants, n_failed, p_part_loss, p_scrap FROM part").fetchone()
    want = con.execute("""
        WITH per_part AS (
            SELECT v.variant, bool_or(v.failed) AS failed,
                   bool_or(s.expect_contact AND coalesce(v.lost, false)) AS loss,
                   bool_or(coalesce(v.fn_max > s.fn_max_limit, false)) AS over,
                   bool_or(coalesce(v.fn_min < s.fn_min_limit, false)) AS under,
                   bool_or(coalesce(v.error_min < s.band_min, false) OR coalesce(v.error_max > s.band_max, false)) AS band
            FROM var v JOIN seg s USING (segment) GROUP BY v.variant)
        SELECT count(*), count(*) FILTER (WHERE failed),
               avg(CASE WHEN loss THEN 1.0 ELSE 0.0 END) FILTER (WHERE NOT failed),
               avg(CASE WHEN loss OR over OR under OR band THEN 1.0 ELSE 0.0 END) FILTER (WHERE NOT failed)
        FROM per_part
    """).fetchone()
    if got[:2] != want[:2] or not close(got[2], want[2]) or not close(got[3], want[3]):
        fail(f"part.parquet (n, failed, p_part_loss, p_scrap) = {got}, DuckDB from variants.parquet {want}")
    checks += 1
    # The segments' durations add up to the recorded steps after the warm-up.
    path_steps = int(meta["grindmc.steps_per_variant"]) - int(meta["grindmc.warmup_steps"])
    total = sum(segments.column("duration").to_pylist())
    if not close(total, path_steps * float(meta["grindmc.time_step_s"])):
        fail(f"durations add up to {total} s, {path_steps} steps of {meta['grindmc.time_step_s']} s recorded")
    checks += 1
    # Inputs join to outcomes on the variant index.
    joined = con.execute("SELECT count(*) FROM var JOIN smp USING (variant)").fetchone()[0]
    if joined != variants.num_rows:
        fail(f"samples join matched {joined} of {variants.num_rows} rows")
    # fn_min is over the step ends, lost also between them (docs/model.md §9):
    # a loss with a positive fn_min lies between two step ends, shorter than a step.
    dt = float(meta["grindmc.time_step_s"])
    bad = con.execute(f"SELECT count(*) FROM var WHERE lost AND fn_min <> 0 AND loss_time >= {dt}").fetchone()[0]
    if bad:
        fail(f"{bad} rows lost for a step or more with fn_min > 0")
    checks += 2
    # Sorted by segment, then variant, declared so, one segment per row group:
    # DuckDB's own view of the row groups' statistics, and pyarrow's dataset
    # keeping only segment 3's row groups for a filter on it.
    var_file = out / "variants.parquet"
    groups = con.execute(f"""
        SELECT row_group_id, min(stats_min_value::INT), max(stats_max_value::INT)
        FROM parquet_metadata('{var_file}') WHERE path_in_schema = 'segment'
        GROUP BY row_group_id ORDER BY row_group_id""").fetchall()
    if any(lo != hi for _, lo, hi in groups):
        fail(f"variants.parquet: a row group spans segments: {groups}")
    if [lo for _, lo, _ in groups] != sorted(lo for _, lo, _ in groups):
        fail(f"variants.parquet: row groups not in segment order: {groups}")
    md = pq.ParquetFile(var_file).metadata
    for k in range(md.num_row_groups):
        sc = md.row_group(k).sorting_columns
        names = [md.schema.column(c.column_index).name for c in sc]
        if names != ["segment", "variant"] or any(c.descending for c in sc):
            fail(f"variants.parquet row group {k}: sorting columns {sc}")
    pairs = list(zip(variants.column("segment").to_pylist(), variants.column("variant").to_pylist()))
    if pairs != sorted(pairs):
        fail("variants.parquet rows are not ordered by segment, then variant")
    import pyarrow.dataset as ds
    fragment = next(iter(ds.dataset(var_file, format="parquet").get_fragments()))
    kept = fragment.split_by_row_group(ds.field("segment") == 3)
    want = sum(1 for _, lo, _ in groups if lo == 3)
    if len(kept) != want or want == 0:
        fail(f"a filter on segment 3 keeps {len(kept)} row groups, want {want}")
    checks += 4
    checks += check_profile(con, out)
    print(f"{checks} passed, 0 failed")


def check_profile(con, out):
    """profile.parquet against stations.parquet in DuckDB: every station's
    median error (quantile_cont, NumPy's rule) and its shares below and
    above the band (a study with [surface]; none without)."""
    profile_file, stations_file = out / "profile.parquet", out / "stations.parquet"
    if not profile_file.exists():
        return 0
    profile = pq.read_table(profile_file).to_pylist()
    units = {f.name: (f.metadata or {}).get(b"unit", b"").decode() for f in pq.read_schema(profile_file)}
    if units["error_p50"] != "m" or units["position"] != "m":
        fail(f"profile.parquet units {units}")
    checks = 1
    for row in profile:
        name = f"station_{row['station']:05d}"
        median, below, above = con.execute(f"""
            SELECT quantile_cont({name}, 0.5),
                   avg(CASE WHEN {name} < {row['band_min'] or 0.0} THEN 1.0 ELSE 0.0 END),
                   avg(CASE WHEN {name} > {row['band_max'] or 0.0} THEN 1.0 ELSE 0.0 END)
            FROM read_parquet('{stations_file}') WHERE {name} IS NOT NULL""").fetchone()
        if not close(median, row["error_p50"], 1e-6):
            fail(f"profile.parquet station {row['station']}: error_p50 {row['error_p50']}, DuckDB {median}")
        if row["judged"] and not (close(below, row["p_below"]) and close(above, row["p_above"])):
            fail(f"profile.parquet station {row['station']}: shares {row['p_below']}, {row['p_above']}, DuckDB {below}, {above}")
        checks += 1
    return checks


if __name__ == "__main__":
    main()
