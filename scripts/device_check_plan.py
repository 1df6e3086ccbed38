#!/usr/bin/env python3
"""What scripts/device_check.sh runs, in which order, under which limits: the steps of each mode
(device, local, local --smoke), the knobs of each bench, the order of the test binaries, and the
tests that the absence of the VGG16 weights skips. `device_check_plan.py MANIFEST` prints it all
(`scripts/device_check.sh plan`); device_check.py imports it. Standard library only."""

import json
import os
import sys

# Tests that need the VGG16 weights (58.9 MB, more than the device call's 64 MiB with the
# binaries): skipped, by name, where the weights are absent, and listed as such.
VGG16_TESTS = {
    "texavatars-tests/perceptual": [
        "lpips_matches_reference",
        "perceptual_matches_reference",
        "perceptual_pair_1_gradient_matches_reference",
        "identical_images_give_zero",
        "weight_file_is_verified",
    ],
    "texavatars-cli/kernel_runner": ["perceptual_reproduces_its_reference_file_through_the_cli"],
    "texavatars-cli/train_perceptual": ["the_perceptual_term_joins_the_fused_gradient_from_its_kick_in"],
    "texavatars-cli/export_eval_cli": ["export_and_eval_a_trained_run"],
}
VGG16_BENCHES = {"texavatars-benches/bench:perceptual"}

# Tests that compile and link a C host (cc, the Vulkan headers, libtexavatars_capi.so beside the
# test binary): none of that travels, so the device check always skips them, by name, and lists
# them as such; the suite here runs them (scripts/provision.sh --tests installs gcc and
# libvulkan-dev).
C_HOST_TESTS = {"texavatars-capi/c_program": ["a_c_host_renders_an_avatar_through_the_c_abi"]}

# Tests that present `texavatars view` to a virtual X server of their own (Xvfb and the X client
# libraries winit loads): the device machine has no window system and none travels, so the device
# check always skips them, by name, and lists them as such; the suite here runs them
# (scripts/provision.sh --tests installs Xvfb). The viewer's bad-input test needs no display.
WINDOW_TESTS = {
    "texavatars-cli/view_cli": [
        "the_presented_image_is_the_runtime_render_and_orbits_and_controls_change_it",
        "a_person_drags_resizes_and_closes_the_window",
    ],
    "texavatars-cli/flame_drive": ["the_viewer_plays_a_flame_sequence_and_its_sliders_move_the_mesh"],
}

# Test binaries first in this order (the kernels the GPU changes most), the rest after.
TEST_ORDER = [
    "texavatars-tests/splat_rasterize",
    "texavatars-tests/splat_project",
    "texavatars-tests/splat_chain",
    "texavatars-tests/radix_sort",
    "texavatars-tests/scan",
    "texavatars-tests/nn_layers",
    "texavatars-tests/nn_stack",
    "texavatars-tests/loss",
    "texavatars-tests/grid_sample",
    "texavatars-tests/texel",
    "texavatars-tests/texel_chain",
    "texavatars-tests/engine",
]

# scripts/test.sh's GPU-assisted-validation pass (out-of-bounds shader accesses): these suites,
# the splatting ones filtered to the cases that reach every kernel variant. Last, budget allowing.
GPU_AV_TESTS = [
    "validation", "fill_copy", "non_finite", "scan", "texel", "grid_sample", "nn_layers", "nn_resize", "nn_stack",
    "adam", "loss", "nn_pool", "perceptual_down", "splat_project", "splat_rasterize", "splat_chain",
]
GPU_AV_FILTERS = ["reference", "edge_sizes", "culling", "non_finite", "splatter_matches"]

# The few binaries a smoke run runs in full (seconds each on lavapipe); the others only list.
SMOKE_TESTS = {"texavatars-tests/fill_copy", "texavatars-tests/validation", "texavatars/checkpoint", "texavatars-engine/reflect"}


def mode_defaults(mode, smoke):
    """Budget and knobs per mode; every number can be overridden by its DC_* variable."""
    if mode == "device":
        d = dict(budget=420, tests_budget=200, jobs=4, threads=4, test_timeout=150, device="NVIDIA", scale=1.0)
    else:
        d = dict(budget=1800, tests_budget=1200, jobs=1, threads=2, test_timeout=900, device="llvmpipe", scale=5.0)
        if smoke:
            d.update(budget=900, tests_budget=300, test_timeout=120)
    env = {
        "budget": "DC_BUDGET_S",
        "tests_budget": "DC_TESTS_BUDGET_S",
        "jobs": "DC_JOBS",
        "threads": "DC_TEST_THREADS",
        "test_timeout": "DC_TEST_TIMEOUT_S",
        "device": "DC_DEVICE",
        "scale": "DC_TIME_SCALE",
    }
    for key, var in env.items():
        if os.environ.get(var):
            d[key] = type(d[key])(os.environ[var])
    return d


def bench_steps(mode, smoke):
    """(step name, binary id, timeout at scale 1, env) of the benchmarks, most valuable first."""
    device = mode == "device"
    # Knobs that keep each bench inside its timeout. On the device the benches' own defaults
    # (full sizes) plus the paper preset at 550×802; on lavapipe the sizes a CPU driver manages.
    train = {"TRAIN_BENCH_ITERS": "20", "TRAIN_BENCH_PAPER_FULL": "1"} if device else {"TRAIN_BENCH_ITERS": "3"}
    splat = {} if device else {"SPLAT_BENCH_MAX_N": "100000", "SPLAT_BENCH_REPS": "2"}
    nn = {} if device else {"NN_BENCH_R": "256", "NN_BENCH_REPS": "1"}
    perceptual = {} if device else {"PERCEPTUAL_BENCH_REPS": "1", "PERCEPTUAL_BENCH_WARMUP": "0"}
    head = [
        ("bench:train", "texavatars/bench:train", 150, train),
        ("bench:splat", "texavatars-benches/bench:splat", 120, splat),
        ("bench:radix_sort", "texavatars-benches/bench:radix_sort", 60, {}),
    ]
    tail = [
        ("bench:engine", "texavatars-benches/bench:engine", 45, {}),
        ("bench:texel", "texavatars-benches/bench:texel", 45, {}),
        ("bench:loss", "texavatars-benches/bench:loss", 45, {}),
        ("bench:nn", "texavatars-benches/bench:nn", 60, nn),
        ("bench:perceptual", "texavatars-benches/bench:perceptual", 60, perceptual),
        ("bench:dataset", "texavatars/bench:dataset", 60, {}),
    ]
    return head, tail


def plan(manifest, mode, smoke):
    d = mode_defaults(mode, smoke)
    head, tail = bench_steps(mode, smoke)
    steps = [
        {"name": "device", "type": "info", "timeout": 30},
        {"name": "selfcheck", "type": "selfcheck", "timeout": 60},
    ]
    for name, binary, timeout, env in head:
        steps.append({"name": name, "type": "bench", "binary": binary, "timeout": timeout, "env": env})
    steps.append({"name": "tests", "type": "tests", "timeout": d["tests_budget"]})
    for name, binary, timeout, env in tail:
        steps.append({"name": name, "type": "bench", "binary": binary, "timeout": timeout, "env": env})
    steps.append({"name": "tests:gpu-av", "type": "tests", "timeout": d["tests_budget"], "env": {"TEXAVATARS_GPU_AV": "1"},
                  "only": ["texavatars-tests/" + t for t in GPU_AV_TESTS],
                  "args_for": {f"texavatars-tests/{t}": GPU_AV_FILTERS for t in ("splat_project", "splat_rasterize", "splat_chain")}})
    for s in steps:
        if s["type"] != "tests":
            s["timeout"] = s["timeout"] * d["scale"]
    known = {b["id"] for b in manifest["binaries"]}
    benches = sorted(b["id"] for b in manifest["binaries"] if b["role"] == "bench")
    listed = {s.get("binary") for s in steps}
    # A bench added later still runs, with a default budget, before the tail's end.
    for b in benches:
        if b not in listed:
            steps.append({"name": "bench:" + b.split(":")[-1], "type": "bench", "binary": b, "timeout": 60 * d["scale"], "env": {}})
    for s in steps:
        if s["type"] == "bench" and s["binary"] not in known:
            s["missing"] = True
    only = [x.strip() for x in os.environ.get("DC_STEPS", "").split(",") if x.strip()]
    if only:
        for s in steps:
            if not any(s["name"] == o or s["name"].startswith(o) for o in only):
                s["excluded"] = True
    return d, steps


def ordered_tests(manifest):
    tests = [b for b in manifest["binaries"] if b["role"] == "test"]
    rank = {t: i for i, t in enumerate(TEST_ORDER)}
    crate = {"texavatars-tests": 0, "texavatars-engine": 1, "texavatars": 2}
    return sorted(tests, key=lambda b: (rank.get(b["id"], len(rank)), crate.get(b["package"], 3), b["id"]))


def cmd_plan(a):
    with open(a.manifest) as f:
        manifest = json.load(f)
    for mode, smoke in (("device", False), ("local", False), ("local", True)):
        d, steps = plan(manifest, mode, smoke)
        label = mode + (" --smoke" if smoke else "")
        print(f"== {label}: budget {d['budget']} s, tests phase {d['tests_budget']} s, {d['jobs']} binaries at once × "
              f"{d['threads']} threads, {d['test_timeout']} s per binary, device \"{d['device']}\"")
        for s in steps:
            flags = " (excluded by DC_STEPS)" if s.get("excluded") else ""
            flags += " (NOT BUILT)" if s.get("missing") else ""
            env = " ".join(f"{k}={v}" for k, v in s.get("env", {}).items())
            print(f"  {s['name']:<20} ≤{s['timeout']:>6.0f} s  {env}{flags}")
    tests = ordered_tests(manifest)
    print(f"== {len(tests)} test binaries, in this order:")
    print("  " + " ".join(t["id"] for t in tests))
    print(f"== VGG16-only tests (skipped where the weights are absent): "
          f"{sum(len(v) for v in VGG16_TESTS.values())} in {len(VGG16_TESTS)} binaries; benches: {' '.join(sorted(VGG16_BENCHES))}")
    print(f"== C-host tests (always skipped: no C toolchain travels): "
          f"{' '.join(f'{b}::{t}' for b, ts in sorted(C_HOST_TESTS.items()) for t in ts)}")
    print(f"== window tests (always skipped: no X server travels): "
          f"{' '.join(f'{b}::{t}' for b, ts in sorted(WINDOW_TESTS.items()) for t in ts)}")


def main():
    if len(sys.argv) != 2:
        sys.exit("usage: device_check_plan.py .device/manifest.json")

    class Args:
        manifest = sys.argv[1]

    cmd_plan(Args)


if __name__ == "__main__":
    main()
