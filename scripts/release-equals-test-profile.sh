#!/usr/bin/env bash
# The results of the test-profile binary (what `.ci/run` runs after the test
# suite: opt-level 1, overflow checks) equal a release build's bit for bit:
# every study, every CPU kernel this machine runs, every result file and
# column (TESTING.md, "The binary CI runs"). Builds both profiles; a release
# build with fat LTO takes about 7 minutes on two cores. Needs pyarrow.
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build -q --release
# target/debug/grindmc as `cargo test` builds it (with the dev-dependencies' features).
cargo test -q --no-run
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
kernels="scalar portable avx2"
grep -q avx512f /proc/cpuinfo && kernels="$kernels avx512"
grep -q avx2 /proc/cpuinfo || kernels="scalar portable"
for study in studies/basin-mixer.toml studies/kitchen-spout.toml studies/bench/basin-mixer-short.toml; do
  for kernel in $kernels; do
    for sampling in mc lhs sobol; do
      name="$(basename "$study" .toml)-$kernel-$sampling"
      for profile in release debug; do
        "./target/$profile/grindmc" run "$study" --variants 1000 --backend cpu --cpu-kernel "$kernel" \
          --sampling "$sampling" --out "$work/$profile-$name" >/dev/null
      done
      python3 tests/clients/same_results.py "$work/release-$name" "$work/debug-$name" >/dev/null
      echo "$name: release = test profile, bit for bit"
    done
  done
done
