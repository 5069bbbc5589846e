"""Reads a `grindmc tune` folder with pyarrow, DuckDB and Python's tomllib:
one tune.parquet row per segment of the study; the tuned study file differs
from the original only in delta_start/delta_end lines, each naming its old
value, and its values are tune.parquet's; every chosen shift of a feasible
segment lies in its window; each tuned segment's curve has its candidates,
with counts no larger than the variants.

With RUN_DIR (a plain `grindmc run` of TUNE_DIR/tuned.toml with the
verification's seed and variant count) and RC (tune's exit status), the
answer itself is checked against that independent run: every verification
share tune.parquet reports is the run's, every segment's verdict recomputed
from the run's counts (Wilson 95 % interval, written out here) against
tune.parquet's targets is tune's `verify_verdict`, the part's scrap is the
run's, and tune's exit status follows from those verdicts and the search's
feasibility (0 all pass, 6 any fail or infeasible, 7 otherwise).

Usage: python3 tests/clients/check_tune.py TUNE_DIR STUDY.toml [RUN_DIR RC]
"""

import math

import sys
import tomllib
from pathlib import Path

import duckdb
import pyarrow.parquet as pq


def fail(message):
    print(f"FAIL: {message}")
    sys.exit(1)


Z95 = 1.959963984540054
ORDER = {"pass": 0, "undecided": 1, "fail": 2}


def wilson(k, n):
    p = k / n
    d = 1 + Z95 * Z95 / n
    centre = (p + Z95 * Z95 / (2 * n)) / d
    half = Z95 / d * math.sqrt(max(p * (1 - p) / n + Z95 * Z95 / (4 * n * n), 0.0))
    return centre - half, centre + half


def verdict(p, n, target):
    lo, hi = wilson(round(p * n), n)
    return "pass" if hi <= target else "fail" if lo > target else "undecided"


def check_against_run(folder, rows, run, rc):
    """The tune's verification claims against an independent plain run."""
    segments = {r["segment"]: r for r in pq.read_table(run / "segments.parquet").to_pylist()}
    part = pq.read_table(run / "part.parquet").to_pylist()[0]
    meta = {k.decode(): v.decode() for k, v in pq.read_metadata(folder / "tune.parquet").metadata.items()}
    if int(meta["grindmc.tune_verify_variants"]) != part["n_variants"]:
        fail(f"the run has {part['n_variants']} variants, the verification {meta['grindmc.tune_verify_variants']}")
    if abs(float(meta["grindmc.tune_verify_p_scrap"]) - part["p_scrap"]) > 1e-12:
        fail(f"verification p_scrap {meta['grindmc.tune_verify_p_scrap']}, the run's {part['p_scrap']}")
    worst = []
    for r in rows:
        g = segments[r["segment"]]
        n = g["n_variants"] - g["n_failed"]
        judged = []
        for share in ("p_loss", "p_over", "p_under"):
            if r[f"verify_{share}"] != g[share]:
                fail(f"{r['segment_name']}: verify_{share} {r[f'verify_{share}']}, the run's {g[share]}")
            if r[f"target_{share}"] is not None and g[share] is not None:
                judged.append(verdict(g[share], n, r[f"target_{share}"]))
        want = max(judged, key=ORDER.get) if judged else None
        if r["verify_verdict"] != want:
            fail(f"{r['segment_name']}: verify_verdict {r['verify_verdict']}, recomputed {want} from the run")
        if want:
            worst.append(want)
    if part["target_scrap"] is not None:
        worst.append(verdict(part["p_scrap"], part["n_variants"] - part["n_failed"], part["target_scrap"]))
    infeasible = any(r["feasible"] is False for r in rows)
    overall = max(worst, key=ORDER.get) if worst else "pass"
    expected = 6 if infeasible or overall == "fail" else {"pass": 0, "undecided": 7}[overall]
    if rc != expected:
        fail(f"tune exited {rc}; its verdicts and feasibility say {expected}")
    return len(worst)


def main():
    folder, study_file = Path(sys.argv[1]), Path(sys.argv[2])
    study = tomllib.loads(study_file.read_text())
    tuned_text = (folder / "tuned.toml").read_text()
    tuned = tomllib.loads(tuned_text)
    rows = pq.read_table(folder / "tune.parquet").to_pylist()
    segments = study["path"]["segment"]
    if len(rows) != len(segments):
        fail(f"{len(rows)} rows for {len(segments)} segments")
    for r, seg, new in zip(rows, segments, tuned["path"]["segment"]):
        before = (seg["delta_start"], seg.get("delta_end", seg["delta_start"]))
        after = (new["delta_start"], new.get("delta_end", new["delta_start"]))
        if (r["delta_start_before"], r["delta_end_before"]) != before:
            fail(f"{r['segment_name']}: before {r['delta_start_before']}, {r['delta_end_before']} vs the study's {before}")
        if (r["delta_start"], r["delta_end"]) != after:
            fail(f"{r['segment_name']}: tuned {r['delta_start']}, {r['delta_end']} vs tuned.toml's {after}")
        if r["feasible"] and not (r["delta_shift_lo"] <= r["delta_shift"] <= r["delta_shift_hi"]):
            fail(f"{r['segment_name']}: shift {r['delta_shift']} outside [{r['delta_shift_lo']}, {r['delta_shift_hi']}]")
        if r["tuned"] == (r["note"] is not None):
            fail(f"{r['segment_name']}: tuned {r['tuned']} with note {r['note']!r}")
    # Only infeed lines changed, and each names the value it had.
    old_lines, new_lines = study_file.read_text().splitlines(), tuned_text.splitlines()
    if len(old_lines) != len(new_lines):
        fail(f"{len(old_lines)} lines became {len(new_lines)}")
    changed = 0
    for a, b in zip(old_lines, new_lines):
        if a != b:
            changed += 1
            key = a.split("=")[0].strip()
            old = a.split("=")[1].split("#")[0].strip()
            if key not in ("delta_start", "delta_end") or f"tuned by grindmc tune; was {old}" not in b:
                fail(f"changed line {a!r} -> {b!r}")
    # DuckDB: the curves of every tuned segment, counts within the variants.
    con = duckdb.connect()
    curves = str(folder / "tune_curves.parquet")
    bad = con.execute(f"SELECT count(*) FROM '{curves}' WHERE lost > n OR over > n OR under > n").fetchone()[0]
    if bad:
        fail(f"{bad} curve rows count more than their variants")
    tuned_segments = {r["segment"] for r in rows if r["tuned"]}
    drawn = {s for (s,) in con.execute(f"SELECT DISTINCT segment FROM '{curves}' WHERE spread IS NULL").fetchall()}
    if drawn != tuned_segments:
        fail(f"curves for segments {sorted(drawn)}, tuned {sorted(tuned_segments)}")
    meta = {k.decode(): v.decode() for k, v in pq.read_metadata(folder / "tune.parquet").metadata.items()}
    evaluations = int(meta["grindmc.tune_evaluations"])
    candidates = con.execute(f"SELECT count(*) FROM '{curves}'").fetchone()[0]
    # One evaluation per new candidate, plus the tuned program's whole path.
    if evaluations != candidates + 1:
        fail(f"{evaluations} evaluations in the metadata, {candidates} candidates in the curves")
    verified = ""
    if len(sys.argv) > 3:
        judged = check_against_run(folder, rows, Path(sys.argv[3]), int(sys.argv[4]))
        verified = f"; {judged} verdicts and the exit status recomputed from an independent run"
    print(
        f"ok: {folder.name}: {len(rows)} segments, {len(tuned_segments)} tuned, {changed} infeed lines changed, "
        f"{candidates} candidates, read with pyarrow, DuckDB and tomllib{verified}"
    )


if __name__ == "__main__":
    main()
