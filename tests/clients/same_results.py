"""Two results folders hold the same values: every result file, every
column, every row (Arrow equality, metadata aside, which names how and
where each was made). Used for a Slurm array + merge against one run.

    python3 same_results.py SINGLE MERGED
"""

import sys
from pathlib import Path

import pyarrow.parquet as pq

FILES = ["segments.parquet", "part.parquet", "variants.parquet", "samples.parquet", "sensitivity.parquet"]


def main(a: str, b: str) -> None:
    for name in FILES:
        ta, tb = pq.read_table(Path(a) / name), pq.read_table(Path(b) / name)
        assert ta.schema.names == tb.schema.names, f"{name}: columns {ta.schema.names} vs {tb.schema.names}"
        assert ta.num_rows == tb.num_rows > 0, f"{name}: {ta.num_rows} vs {tb.num_rows} rows"
        for col in ta.schema.names:
            if not ta.column(col).equals(tb.column(col)):
                raise AssertionError(f"{name}: column {col} differs between {a} and {b}")
        print(f"{name}: {ta.num_rows} rows, {len(ta.schema.names)} columns equal")


if __name__ == "__main__":
    main(*sys.argv[1:3])
