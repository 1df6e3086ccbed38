#!/usr/bin/env bash
# Fuzzes every reader of outside bytes for SECONDS each (default 10), one libFuzzer process at a
# time, seeded from the committed fuzz/corpus and fuzz/regressions, into a temporary corpus (the
# checkout stays clean). Fails on any finding: a crash, an input over -timeout, an allocation over
# -malloc_limit_mb or a process over -rss_limit_mb; the input is kept and its path printed.
# Needs `cargo +nightly` and cargo-fuzz; without them it says so and exits 0 (the committed inputs
# are replayed on stable by `cargo test --workspace --test corpus` either way).
#   scripts/fuzz.sh [SECONDS] [TARGET...]
#   FUZZ_TARGET_DIR (default $HOME/.cache/texavatars/fuzz-target): the nightly build's target dir.
set -euo pipefail
cd "$(dirname "$0")/.."
seconds="${1:-10}"
shift || true
if ! cargo +nightly --version >/dev/null 2>&1; then
    echo "fuzz: skipped: no nightly toolchain (rustup toolchain install nightly)"
    exit 0
fi
if ! cargo +nightly fuzz --version >/dev/null 2>&1; then
    echo "fuzz: skipped: cargo-fuzz is not installed (cargo +nightly install cargo-fuzz --locked)"
    exit 0
fi
target_dir="${FUZZ_TARGET_DIR:-$HOME/.cache/texavatars/fuzz-target}"
fuzz_dir=fuzz/libfuzzer
# -a: debug assertions and overflow checks, so that arithmetic on a header field that wraps is a finding.
echo "== fuzz: building the targets (nightly, $target_dir)"
nice -n 10 cargo +nightly fuzz build -O -a --fuzz-dir "$fuzz_dir" --target-dir "$target_dir"
bin="$target_dir/x86_64-unknown-linux-gnu/release"
if [ "$#" -gt 0 ]; then
    targets=("$@")
else
    targets=()
    for f in "$fuzz_dir"/fuzz_targets/*.rs; do targets+=("$(basename "$f" .rs)"); done
fi
work="$(mktemp -d)"
trap 'rm -rf "$work"' EXIT
failed=()
for t in "${targets[@]}"; do
    mkdir -p "$work/$t/corpus" "$work/$t/artifacts"
    cp fuzz/corpus/"$t"/* fuzz/regressions/"$t"/* "$work/$t/corpus/"
    start=$SECONDS
    if nice -n 10 "$bin/$t" -max_total_time="$seconds" -rss_limit_mb=2048 -malloc_limit_mb=512 -timeout=5 \
        -print_final_stats=1 -artifact_prefix="$work/$t/artifacts/" "$work/$t/corpus" >"$work/$t/log" 2>&1; then
        status=ok
    else
        status=FAILED
        failed+=("$t")
        mkdir -p fuzz-findings
        cp -r "$work/$t/artifacts" "fuzz-findings/$t"
        tail -n 40 "$work/$t/log" >&2
    fi
    runs=$(sed -n 's/^stat::number_of_executed_units: *//p' "$work/$t/log" | tail -n 1)
    echo "fuzz: $t: $status, ${runs:-?} runs in $((SECONDS - start)) s, corpus $(ls "$work/$t/corpus" | wc -l) inputs"
done
if [ "${#failed[@]}" -gt 0 ]; then
    echo "fuzz: findings in ${failed[*]}; the inputs are under fuzz-findings/ (minimize with" \
        "cargo +nightly fuzz tmin --fuzz-dir $fuzz_dir TARGET INPUT, fix, add to fuzz/regressions/TARGET/)" >&2
    exit 1
fi
