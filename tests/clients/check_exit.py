"""A `grindmc run`'s exit status against the verdicts its files hold, read
with pyarrow: 6 when any target fails, 7 when none fails and some is
undecided, 0 when all pass or the study has no targets (docs/commands.md,
"Exit codes"). With EXPECT (a comma-separated list of the verdicts the run
must hold, e.g. "fail,undecided,pass"), each of them must occur: a study
meant to exercise every verdict really does.

Usage: python3 tests/clients/check_exit.py RESULTS_DIR RC [EXPECT]
"""

import sys
from pathlib import Path

import pyarrow.parquet as pq


def fail(message):
    print(f"FAIL: {message}")
    sys.exit(1)


def verdicts(folder):
    found = []
    segments = pq.read_table(folder / "segments.parquet").to_pylist()
    for row in segments:
        for share in ("p_loss", "p_over", "p_under"):
            v = row.get(f"verdict_{share}")
            if v is not None:
                found.append(v)
    for row in pq.read_table(folder / "part.parquet").to_pylist():
        if row.get("verdict_scrap") is not None:
            found.append(row["verdict_scrap"])
    return found


def main():
    if len(sys.argv) not in (3, 4):
        fail(__doc__)
    folder, rc = Path(sys.argv[1]), int(sys.argv[2])
    found = verdicts(folder)
    unknown = set(found) - {"pass", "fail", "undecided"}
    if unknown:
        fail(f"{folder}: verdicts {sorted(unknown)} are none of pass, fail, undecided")
    expected = 6 if "fail" in found else 7 if "undecided" in found else 0
    if rc != expected:
        fail(f"{folder}: exit {rc}, but its verdicts ({len(found)}) say {expected}")
    if len(sys.argv) == 4:
        for want in sys.argv[3].split(","):
            if want not in found:
                fail(f"{folder}: no target is {want}; the study is meant to hold every verdict")
    print(f"{folder}: exit {rc} follows from its {len(found)} verdicts")


main()
