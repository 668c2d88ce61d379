#!/usr/bin/env bash
# Runs every fuzz target (fuzz/, cargo-fuzz on the nightly toolchain) for SECONDS each, JOBS at a
# time, growing the committed corpora in fuzz/corpus/TARGET and copying every crash into
# fuzz/regressions/TARGET (replayed by `cargo test --test fuzz_regression`, on stable, in CI).
# Then each corpus is minimised (cargo fuzz cmin) so the repo stays small.
#
#   scripts/fuzz.sh [SECONDS] [JOBS] [TARGET...]      (default 600 s, 1 job, every target)
#
# Needs: rustup toolchain nightly, cargo install cargo-fuzz. libFuzzer's own seed is fixed
# (-seed=1) so a run can be repeated; the time limit makes its length depend on the machine.
set -euo pipefail
cd "$(dirname "$0")/../fuzz"
secs=${1:-600}
jobs=${2:-1}
shift 2 || true
targets=("$@")
if [ ${#targets[@]} -eq 0 ]; then
  mapfile -t targets < <(cargo +nightly fuzz list)
fi
cargo +nightly fuzz build -O --debug-assertions
run_one() {
  t=$1
  mkdir -p "corpus/$t" "artifacts/$t" "regressions/$t"
  # ONNX inputs are parsed by tract: slower per input, so a shorter length cap.
  len=65536; [ "$t" = onnx ] && len=4096
  echo "fuzz $t for $secs s" >&2
  cargo +nightly fuzz run -O --debug-assertions "$t" "corpus/$t" -- \
    -max_total_time="$secs" -max_len="$len" -seed=1 -print_final_stats=1 \
    > "artifacts/$t.log" 2>&1 || true
  for c in artifacts/"$t"/crash-* artifacts/"$t"/oom-* artifacts/"$t"/timeout-*; do
    [ -e "$c" ] && cp "$c" "regressions/$t/"
  done
  grep -E "stat::number_of_executed_units|stat::peak_rss_mb|cov:" "artifacts/$t.log" | tail -3 >&2 || true
}
export -f run_one
export secs
printf '%s\n' "${targets[@]}" | xargs -P "$jobs" -I{} bash -c 'run_one {}'
for t in "${targets[@]}"; do
  cargo +nightly fuzz cmin -O --debug-assertions "$t" "corpus/$t" >/dev/null 2>&1 || true
done
du -sh corpus regressions >&2
