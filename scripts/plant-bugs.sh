#!/usr/bin/env bash
# Plants each bug of TESTING.md's table, one at a time, in a scratch copy of
# the working tree, runs the tests that should catch it, and reports whether
# they failed (caught) or passed (missed). Leaves the working tree alone.
#
#   scripts/plant-bugs.sh            # every bug
#   scripts/plant-bugs.sh NAME...    # the named ones
#
# GPU bugs need a GPU adapter (lavapipe: apt-get install mesa-vulkan-drivers).
set -euo pipefail
cd "$(dirname "$0")/.."
root=$(pwd)
scratch=$(mktemp -d)
trap 'rm -rf "$scratch"' EXIT
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$root/target/plant-bugs}"
logs="$CARGO_TARGET_DIR/plant-bugs-logs"
mkdir -p "$logs"
export XDG_RUNTIME_DIR="${XDG_RUNTIME_DIR:-$(mktemp -d)}"

# name @@ file @@ perl substitution (applied with -0pe) @@ test filter
bugs=(
  "friction-tilt-sign@@src/model/mod.rs@@s/let theta3 = alpha \+ mu.atan\(\);/let theta3 = alpha - mu.atan();/@@known_answers"
  "cpu-penetration-without-ramp-term@@src/model/mod.rs@@s/c.delta_rate.mul_add\(tau, c.delta_start\)/c.delta_start/@@ramp"
  "ramp-dropped@@src/study/mod.rs@@s/delta_rate: \(d1 - d0\) \/ duration,/delta_rate: 0.0,/@@ramp"
  "quantile-off-by-one@@src/stats/mod.rs@@s/let lo = h.floor\(\) as usize;/let lo = (h.floor() as usize).saturating_sub(1);/@@statistics"
  "wilson-z-1645@@src/stats/mod.rs@@s/pub const Z95: f64 = 1.959964;/pub const Z95: f64 = 1.645;/@@statistics"
  "runout-dropped@@src/model/mod.rs@@s/runout: f\(&\|m, _\| m.kappa \* m.eccentricity\),/runout: f(\&|_, _| 0.0),/@@known_answers"
  "wgsl-damping-swapped@@kernels/model.wgsl@@s/resultant \* seg.h0 - \(seg.d1 \+ seg.d2\) \* v.x \+ seg.d2 \* v.y/resultant * seg.h0 - (seg.d1 + seg.d2) * v.x + seg.d1 * v.y/@@gpu"
  "wgsl-loss-run-never-reset@@kernels/integrate.wgsl@@s/\} else \{\n                st.run = 0u;\n            \}/}/@@metrics"
  "cpu-first-loss-one-step-early@@src/engine/cpu.rs@@s/L::splat\(self.steps \+ 1.0\)/L::splat(self.steps.max(1.0))/@@metrics"
  "wgsl-harmonic-half-step@@kernels/integrate.wgsl@@s/harmonic_half \+= harmonic_force_half\(h0\);/harmonic_half += harmonic_force(h0);/@@gpu_agrees"
)

want=("$@")
printf '%-36s %-8s %s\n' "bug" "result" "tests"
for entry in "${bugs[@]}"; do
  name=${entry%%@@*}; rest=${entry#*@@}
  file=${rest%%@@*}; rest=${rest#*@@}
  subst=${rest%@@*}; filter=${rest##*@@}
  if [ ${#want[@]} -gt 0 ] && [[ ! " ${want[*]} " == *" $name "* ]]; then
    continue
  fi
  rm -rf "$scratch/tree"
  mkdir -p "$scratch/tree"
  git ls-files -z | xargs -0 -I{} cp --parents {} "$scratch/tree/"
  before=$(sha256sum "$scratch/tree/$file")
  perl -0pi -e "$subst" "$scratch/tree/$file"
  if [ "$before" = "$(sha256sum "$scratch/tree/$file")" ]; then
    printf '%-36s %-8s %s\n' "$name" "NOT-APPLIED" "$file"
    continue
  fi
  if (cd "$scratch/tree" && cargo test -q --test main "$filter" >"$logs/$name.log" 2>&1); then
    printf '%-36s %-8s %s\n' "$name" "missed" "$filter"
  else
    failed=$(grep -oE '^    [a-z_:0-9]+$' "$logs/$name.log" | tr -d ' ' | paste -sd, -)
    printf '%-36s %-8s %s: %s\n' "$name" "caught" "$filter" "${failed:-see $logs/$name.log}"
  fi
done
