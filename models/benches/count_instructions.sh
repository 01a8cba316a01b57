#!/usr/bin/env bash
# Instructions a step of each benchmark case (examples/step_loop.rs) executes, counted by
# callgrind: a count does not move when the machine is busy, so it compares two builds exactly
# where criterion's times cannot (they move by 25 % or more on a shared machine). Not a time:
# divisions, square roots and cache misses cost more than other instructions.
#   models/benches/count_instructions.sh [OTHER_BUILD_DIR]
# With OTHER_BUILD_DIR (the target directory of another checkout, where the example was built
# with `cargo build --release -p models --example step_loop`) it counts that build's too.
set -euo pipefail
command -v valgrind >/dev/null || { echo "needs valgrind (apt-get install valgrind)" >&2; exit 1; }
root=$(cd "$(dirname "$0")/../.." && pwd)
(cd "$root" && cargo build --release -q -p models --example step_loop)
builds=("$root/target")
[ $# -ge 1 ] && builds+=("$1")
count() { # binary case steps
  valgrind --tool=callgrind --callgrind-out-file=/dev/null "$1" "$2" "$3" 2>&1 |
    sed -n 's/.*Collected : \([0-9]*\).*/\1/p'
}
steps=10000
printf "%-24s" case; for b in "${builds[@]}"; do printf " %14s" "$(basename "$b")"; done; echo
for case in bias bias-predict bias-clone bias-hand-written bias-iterated bias-unscented pendulum pendulum-hand-written attitude; do
  printf '%-24s' "$case"
  for b in "${builds[@]}"; do
    bin=$b/release/examples/step_loop
    # The loop's count less the program's own start, per step.
    start=$(count "$bin" "$case" 0) || { printf ' %14s' -; continue; }
    total=$(count "$bin" "$case" $steps) || { printf ' %14s' -; continue; }
    printf ' %14.0f' "$(echo "($total - $start) / $steps" | bc -l)"
  done
  echo
done
