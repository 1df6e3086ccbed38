#!/usr/bin/env bash
# The test suite: provisions what it needs, then runs every crate's tests (release mode: the
# kernel tests reach 10^8 elements) on lavapipe with the Khronos validation layer —
# any validation warning or error fails a test — and runs the kernel suites once more under
# GPU-assisted validation (out-of-bounds shader accesses), and once per subgroup size from 4 to
# 64 lanes (llvmpipe's vector width sets it), since no kernel may assume one.
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/provision.sh --tests
# Tests run on lavapipe unless TEXAVATARS_DEVICE names another device.
export TEXAVATARS_DEVICE="${TEXAVATARS_DEVICE:-llvmpipe}"
cargo test --release --workspace --all-targets
TEXAVATARS_GPU_AV=1 cargo test --release -p texavatars-tests --test validation --test fill_copy --test non_finite --test scan --test texel --test grid_sample --test nn_layers --test nn_resize --test nn_stack --test adam --test loss --test nn_pool --test perceptual_down
# GPU-AV instruments every pipeline (slow on lavapipe): the splatting suites' reference,
# edge-size, culling and non-finite cases, which between them reach every kernel variant.
TEXAVATARS_GPU_AV=1 cargo test --release -p texavatars-tests --test splat_project --test splat_rasterize --test splat_chain \
    -- reference edge_sizes culling non_finite splatter_matches
for width in 128 512 1024 2048; do
    echo "== subgroup size $((width / 32)) (LP_NATIVE_VECTOR_WIDTH=$width)"
    LP_NATIVE_VECTOR_WIDTH=$width cargo test --release -p texavatars-tests --test engine --test scan --test radix_sort \
        --test splat_rasterize --test splat_chain --test nn_layers --test nn_stack --test loss \
        -- --skip two_to_the_20_and_24 --skip scan_past_65535_workgroups --skip embedding --skip two_to_the_24
done
