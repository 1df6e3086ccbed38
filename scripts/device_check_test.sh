#!/usr/bin/env bash
# A dry run of scripts/device_check.py (and device_check_pack.py's collecting) with stand-in binaries (shell scripts that print what
# libtest, the CLI and the benches print): collecting a pack from cargo's messages, the baked
# path of the CLI, per-binary timeouts, crashes, failures, the VGG16 and window skips, the budget cutting
# the tail, the device gate, and the files in $OUT. Seconds, no GPU, no build; not part of
# scripts/test.sh (the real thing is `scripts/device_check.sh --local`, which rebuilds nothing
# but runs every binary).
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
t="$(mktemp -d /tmp/device-check-test.XXXXXX)"
trap 'rm -rf "$t"' EXIT
root="$t/repo"
target="$t/target"
mkdir -p "$root/tests/reference" "$root/cli" "$root/trainer/tests/reference" "$root/scripts" "$root/benches" "$target/release/deps" "$t/tools"
echo reference >"$root/tests/reference/a.safetensors"
echo fixture >"$root/trainer/tests/reference/b.safetensors"
echo converter >"$root/scripts/convert_vgg16.py"

fake() { # fake NAME BODY: an executable stand-in in the target dir
    printf '#!/usr/bin/env bash\n%s\n' "$2" >"$target/release/deps/$1"
    chmod +x "$target/release/deps/$1"
}
result() { echo "test result: $1. $2 passed; $3 failed; $4 ignored; 0 measured; 0 filtered out; finished in 0.01s"; }
fake cli 'if [ "$1" = selfcheck ]; then echo "Vulkan devices:"; echo "  Fake GPU 9000"; echo "using \"${FAKE_DEVICE:-Fake GPU 9000}\" (DiscreteGpu), subgroup size 32"; fi'
cp "$target/release/deps/cli" "$target/release/texavatars"
# Reads a reference file through the path baked in at build time, from its package folder.
fake passing "[ \"\$(pwd -P)\" = \"$root-moved/tests\" ] || { echo \"wrong cwd \$(pwd -P)\"; exit 3; }; grep -q reference $root/tests/reference/a.safetensors || exit 4; echo 'test a ... ok'; $(declare -f result); result ok 2 0 1"
fake failing "echo 'test a ... ok'; echo 'test b ... FAILED'; $(declare -f result); result FAILED 1 1 0; exit 101"
fake hanging 'echo "test slow ... ok"; sleep 600'
fake crashing 'echo "test a ... ok"; kill -SEGV $$'
fake needs_vgg "echo \"args: \$*\"; case \"\$*\" in *'--skip lpips_matches_reference'*) ;; *) echo 'not skipped'; exit 1;; esac; $(declare -f result); result ok 1 0 0"
fake nolines 'echo "some output"'
fake needs_window "case \"\$*\" in *'--skip a_person_drags_resizes_and_closes_the_window'*) ;; *) echo 'not skipped'; exit 1;; esac; $(declare -f result); result ok 1 0 0"
fake passing_anywhere "$(declare -f result); result ok 1 0 0"
fake bench_ok 'echo "bench table"; [ "$1" = --bench ] && echo "{\"bench\": \"splat\", \"results\": []}" >"$BENCH_OUT_DIR/splat.json"; true'
fake bench_train 'echo "{\"bench\": \"train\", \"cases\": [{\"case\": \"small\", \"wall_ms_per_iteration\": 1.5}]}" >"$BENCH_OUT_DIR/train.json"'
fake bench_slow 'sleep 600'
fake bench_stdout 'echo "{\"bench\": \"dataset\", \"runs\": []}"'

# Cargo's messages for these, as `cargo test/bench --no-run --message-format=json` writes them.
msg() { # msg PACKAGE_DIR PACKAGE KIND NAME TEST EXECUTABLE
    printf '{"reason":"compiler-artifact","package_id":"path+file://%s/%s#%s@0.1.0","manifest_path":"%s/%s/Cargo.toml","target":{"kind":["%s"],"name":"%s"},"profile":{"test":%s},"executable":"%s","fresh":true}\n' \
        "$root" "$1" "$2" "$root" "$1" "$3" "$4" "$5" "$6"
}
{
    msg cli texavatars-cli bin texavatars false "$target/release/texavatars"
    msg tests texavatars-tests test splat_rasterize true "$target/release/deps/passing"
    msg tests texavatars-tests test scan true "$target/release/deps/failing"
    msg tests texavatars-tests test fill_copy true "$target/release/deps/hanging"
    msg tests texavatars-tests test radix_sort true "$target/release/deps/crashing"
    msg tests texavatars-tests test perceptual true "$target/release/deps/needs_vgg"
    msg tests texavatars-tests test validation true "$target/release/deps/nolines"
    msg cli texavatars-cli test view_cli true "$target/release/deps/needs_window"
    msg trainer texavatars test dataset true "$target/release/deps/passing_anywhere"
    msg engine texavatars-engine example render_gaussians true "$target/release/examples/render_gaussians"
    msg benches texavatars-benches bench splat true "$target/release/deps/bench_ok"
    msg trainer texavatars bench train true "$target/release/deps/bench_train"
    msg benches texavatars-benches bench radix_sort true "$target/release/deps/bench_stdout"
    msg benches texavatars-benches bench texel true "$target/release/deps/bench_slow"
    msg trainer texavatars bench dataset true "$target/release/deps/bench_stdout2"
} >"$t/cargo.json"
cp "$target/release/deps/bench_stdout" "$target/release/deps/bench_stdout2"

fail=0
check() { # check DESCRIPTION PYTHON-EXPRESSION (over s = summary.json, steps by name in st)
    if python3 - "$t/out/summary.json" "$2" <<'EOF'; then echo "ok   $1"; else echo "FAIL $1"; fail=1; fi
import json, sys
s = json.load(open(sys.argv[1]))
st = {r["name"]: r for r in s["steps"]}
tb = {b["binary"]: b for b in st.get("tests", {}).get("binaries", [])}
sys.exit(0 if eval(sys.argv[2]) else 1)
EOF
}

mkdir -p "$t/payload/bin"
python3 "$here/device_check_pack.py" --root "$root" --stage "$t/payload" --strip all "$t/cargo.json" >/dev/null
python3 - "$t/payload/manifest.json" <<'EOF' && echo "ok   collect: ids, roles, examples left out, checksums" || { echo "FAIL collect"; fail=1; }
import json, sys
m = json.load(open(sys.argv[1]))
ids = {b["id"]: b for b in m["binaries"]}
assert "texavatars/dataset" in ids and "texavatars/bench:dataset" in ids, ids.keys()
assert ids["texavatars-cli/cli:texavatars"]["role"] == "cli"
assert not any("render_gaussians" in i for i in ids), "an example was packed"
assert ids["texavatars-tests/scan"]["package_dir"] == "tests"
assert set(m["runtime_files"]) == {"tests/reference/a.safetensors", "trainer/tests/reference/b.safetensors", "scripts/convert_vgg16.py"}
EOF
# The first run: on a machine where the checkout is elsewhere (the build's path is free), the
# CLI is not at its baked path and the weights are absent.
rm "$target/release/texavatars"
mv "$root" "$root-moved"
printf '#!/bin/sh\necho "GPU0:"; echo "    deviceName = Fake GPU 9000"; echo "    driverInfo = 1.2.3"\n' >"$t/tools/vulkaninfo"
chmod +x "$t/tools/vulkaninfo"
export HOME="$t/home" TEXAVATARS_VGG16="$t/none.safetensors" DC_TOOLS_BIN="$t/tools" DC_DEVICE="Fake GPU" DC_TIME_SCALE=0.1
DC_BUDGET_S=14 DC_TEST_TIMEOUT_S=3 DC_JOBS=2 python3 "$here/device_check.py" run --mode local --root "$root-moved" \
    --payload "$t/payload" --work "$t/work" --out "$t/out" >"$t/run1.log" 2>&1 || true
check "the CLI copied to its baked path" "'copied to' in ' '.join(s['notes'])"
check "the build's checkout path links to the checkout" "'(symbolic link' in ' '.join(s['notes']) and not any('WARNING' in n for n in s['notes'])"
check "vulkaninfo's device line" "'Fake GPU 9000 (1.2.3)' in st['device']['detail']"
check "the selfcheck's device" "s['device']['selected'] == 'Fake GPU 9000' and st['selfcheck']['status'] == 'ok'"
check "a passing binary ran in its package folder" "tb['texavatars-tests/splat_rasterize']['status'] == 'ok' and tb['texavatars-tests/splat_rasterize']['passed'] == 2"
check "a failing binary names its failed test" "tb['texavatars-tests/scan']['status'] == 'fail' and tb['texavatars-tests/scan']['failed_tests'] == ['b']"
check "a hanging binary is stopped at its timeout" "tb['texavatars-tests/fill_copy']['status'] == 'timeout' and tb['texavatars-tests/fill_copy']['seconds'] < 10"
check "a crash is a crash" "tb['texavatars-tests/radix_sort']['status'] == 'crash'"
check "VGG16 tests skipped by name, and said so" "tb['texavatars-tests/perceptual']['status'] == 'ok' and 'lpips_matches_reference' in tb['texavatars-tests/perceptual']['skipped_vgg16']"
check "window tests skipped by name, and said so" "tb['texavatars-cli/view_cli']['status'] == 'ok' and 'a_person_drags_resizes_and_closes_the_window' in tb['texavatars-cli/view_cli']['skipped_window']"
check "exit 0 without a result line is not a pass" "tb['texavatars-tests/validation']['status'] == 'fail'"
check "the tests step fails when a binary fails" "st['tests']['status'] == 'fail' and st['tests']['totals']['binaries'] == 8"
check "bench reports collected (file and stdout)" "json.load(open(sys.argv[1].replace('summary.json', 'benches.json'))).keys() >= {'splat', 'train', 'radix_sort'}"
check "the train headline" "'small: 1.5 ms/it' in st['bench:train']['detail']"
check "a slow bench is stopped" "st['bench:texel']['status'] == 'timeout'"
check "the budget cuts the tail, visibly" "any(r['status'] == 'skipped' and r['detail'].startswith('budget') for r in s['steps'])"
check "a bench not built is skipped, visibly" "st['bench:engine']['status'] == 'skipped'"
check "finished, with the logs" "s['finished'] and s['in_progress'] is None"
# (Listings go through files: with pipefail, `grep -q` closing a pipe early would fail it.)
ls "$t/out" >"$t/files.txt"
[ "$(tr '\n' ' ' <"$t/files.txt")" = 'benches.json logs.tar.gz summary.json summary.txt ' ] && echo "ok   four files in \$OUT" || { echo "FAIL files in \$OUT: $(ls "$t/out")"; fail=1; }
tar -tzf "$t/out/logs.tar.gz" >"$t/logs.txt"
grep -q 'logs/tests/texavatars-tests_scan.log' "$t/logs.txt" && echo "ok   the logs tarball" || { echo "FAIL logs tarball"; fail=1; }

# The second run: the engine picks another device than the one asked for; nothing else runs.
rm -rf "$t/out" "$t/work"
FAKE_DEVICE="llvmpipe (LLVM 15.0.6, 256 bits)" DC_BUDGET_S=30 python3 "$here/device_check.py" run --mode local --root "$root" \
    --payload "$t/payload" --work "$t/work" --out "$t/out" >"$t/run2.log" 2>&1 && rc=0 || rc=$?
check "the device gate stops the GPU steps" "st['tests']['status'] == 'skipped' and 'not a \"Fake GPU\" device' in st['tests']['detail']"
[ "$rc" != 0 ] && echo "ok   a gated run exits non-zero" || { echo "FAIL a gated run exited 0"; fail=1; }

# The third run: stopped from outside (the device tool's timeout) in the middle of a step.
rm -rf "$t/out" "$t/work"
DC_STEPS=device,selfcheck,bench:texel DC_TIME_SCALE=10 timeout -s TERM 3 python3 "$here/device_check.py" run --mode local \
    --root "$root" --payload "$t/payload" --work "$t/work" --out "$t/out" >"$t/run3.log" 2>&1 || true
check "a stopped run says which step it was in" "not s['finished'] and s['in_progress']['name'] == 'bench:texel'"
grep -q "bench:texel *CUT OFF" "$t/out/summary.txt" && echo "ok   ... in summary.txt too" || { echo "FAIL summary.txt after a stop"; fail=1; }
sleep 0.5
if pgrep -f "$t/payload/bin/bench_slow" >/dev/null; then echo "FAIL the stopped step's process outlived the run"; fail=1; else echo "ok   the stopped step's process ended with the run"; fi

if [ "$fail" != 0 ]; then
    echo "--- first run"; cat "$t/run1.log"; echo "--- second run"; cat "$t/run2.log"; echo "--- third run"; cat "$t/run3.log"
    exit 1
fi
echo "device_check dry run: all checks passed"
