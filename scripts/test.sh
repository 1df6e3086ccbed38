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
# Every later pass selects the workspace too (`--workspace --test NAME`): cargo unifies features over
# the packages selected, so `-p texavatars-tests` alone would build 31 crates (the engine, glam, image,
# serde, ...) and every test binary it names a second time with another feature set: about 4.5 minutes
# of compiling on a fresh 2-core machine for the first such pass, then each test binary again.
# The GPU's code path end to end on lavapipe: TEXAVATARS_DEVICE_PROFILE=gpu makes every per-device
# choice as for a discrete GPU (staged loads in the GEMM and rasterizer, the GPU's GEMM tiles and
# rasterizer rows, the radix sort's reordered tile write, component-major FLAME tables) through the
# trainer's, the runtime's, the C ABI's and the CLI's suites (the CLI's child processes and the
# C ABI's lent contexts read the same variable). Suites that never make a context (file formats, the
# synthetic data, the C header and install) are not run twice.
TEXAVATARS_DEVICE_PROFILE=gpu cargo test --release --workspace --test host_frame --test train_bins \
    --test train_errors --test train_gradient --test train_resume --test train_stream --test c_program \
    --test host_handles --test scenes_and_threads --test ablate_cli --test avatar_runtime --test batch_cli \
    --test demo_cli --test export_eval_cli --test flame_drive --test import_nersemble --test kernel_runner \
    --test profile_cli --test render_cli --test train_cli --test train_health --test train_perceptual \
    --test train_reproducible --test train_resume_cli --test train_small --test view_cli \
    --test fault_capi --test fault_cli --test fault_runtime
TEXAVATARS_GPU_AV=1 cargo test --release --workspace --test validation --test fill_copy --test non_finite --test scan --test texel --test grid_sample --test nn_resize --test adam --test loss --test nn_pool --test perceptual_down --test flame_skin --test texel_chain --test present_pack --test host_frame_kernels --test pipelines
# The implicit-GEMM convolutions stay out of GPU-AV: this validation layer's (1.3.239)
# instrumentation of their unrolled register blocks makes lavapipe's LLVM take over 15 minutes
# to compile one layer's pipelines (23 s without, from an empty Mesa shader cache; the fetch
# kernels CPU drivers run compile faster, but nn_layers' odd-size case under GPU-AV still ran
# past 10 minutes). nn_layers
# checks their bounds instead with guard bands of canary NaNs around every tensor, also inside its
# buffer, on every run; the linear layer, weight-norm and bias passes still run here.
TEXAVATARS_GPU_AV=1 cargo test --release --workspace --test nn_layers -- linear_matches_the_reference_vectors
# GPU-AV instruments every pipeline (slow on lavapipe): the splatting suites' reference,
# edge-size, culling and non-finite cases, which between them reach every kernel variant, and the
# rasterizer behind a host's depth on every load path.
TEXAVATARS_GPU_AV=1 cargo test --release --workspace --test splat_project --test splat_filter3d --test splat_rasterize --test splat_chain \
    --test splat_occlusion -- reference edge_sizes culling non_finite splatter_matches occluded_render_matches
# Per width, nn_layers leaves out its finite differences and its run-to-run and fetch-vs-staged
# comparisons (the gradients they check are compared with the float64 CPU reference at every
# width by the reference, odd-size, multi-tile and tighter-limit cases, which reach every tile
# and both kernel families the width changes). The rasterizer's fetch-vs-staged bit comparison
# runs at the native width only: at other widths llvmpipe's optimizer compiles the two kernels'
# identical float operations differently (ulp-level differences in about 10 % of the position
# gradients at 4 and 16–64 lanes; with GALLIVM_PERF=nopt the pattern moves, 64 lanes agreeing and
# 8 not); every rasterizer case against the CPU reference still runs both kernels at every width.
for width in 128 512 1024 2048; do
    echo "== subgroup size $((width / 32)) (LP_NATIVE_VECTOR_WIDTH=$width)"
    LP_NATIVE_VECTOR_WIDTH=$width cargo test --release --workspace --test engine --test scan --test radix_sort \
        --test splat_rasterize --test splat_chain --test nn_layers --test nn_stack --test loss \
        -- --skip two_to_the_20_and_24 --skip scan_past_65535_workgroups --skip embedding --skip two_to_the_24 \
        --skip adjoints_match_central_finite_differences --skip gradients_are_bit_identical_run_to_run \
        --skip fetch_and_staged_kernels_agree_bit_for_bit --skip fetch_and_staged_rasterizers_agree_bit_for_bit
done
# `texavatars batch` on a real Slurm: a one-node cluster on localhost, started and stopped here.
scripts/test_slurm.sh
