#!/usr/bin/env bash
# The test suite: provisions what it needs, then runs every crate's tests (release mode: the
# kernel tests reach 10^8 elements) on lavapipe with the Khronos validation layer —
# any validation warning or error fails a test — and runs the kernel suites once more under
# GPU-assisted validation (out-of-bounds shader accesses).
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/provision.sh --tests
# Tests run on lavapipe unless TEXAVATARS_DEVICE names another device.
export TEXAVATARS_DEVICE="${TEXAVATARS_DEVICE:-llvmpipe}"
cargo test --release --workspace --all-targets
TEXAVATARS_GPU_AV=1 cargo test --release -p texavatars-tests --test validation --test fill_copy --test scan
