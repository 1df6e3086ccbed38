#!/usr/bin/env bash
# The one-call GPU check (issue 16, part 5): every test binary on the device's GPU with the
# validation layer on, the self-check, the device's properties and every benchmark, in ONE call
# of the device tool (at most 8 minutes), with JSON and text coming back under $OUT.
#
#   scripts/device_check.sh pack       here: build the release CLI and every test and bench
#                                      binary, strip them into one xz archive, fetch the Vulkan
#                                      loader, validation-layer and vulkaninfo packages (.deb) and
#                                      write it all to .device/ (ignored; it travels by `carry`);
#                                      prints the exact device call to make
#   scripts/device_check.sh run        there (the device machine): unpack, set up the loader and the
#                                      validation layer, run every step under a time budget, write
#                                      summary.json, summary.txt, benches.json, logs.tar.gz to $OUT
#   scripts/device_check.sh --local    the same run steps here, on lavapipe, from the same .device/
#                                      (tests the packing too), with the GPU's per-device choices
#                                      (TEXAVATARS_DEVICE_PROFILE=gpu unless set); --smoke: short
#   scripts/device_check.sh plan       print the steps, their budgets and what would be skipped
#                                      (reads .device/ only; runs nothing)
#
# Knobs (environment): DC_BUDGET_S (whole run; device 420), DC_TESTS_BUDGET_S (the test phase),
# DC_JOBS (test binaries at once), DC_TEST_THREADS (libtest threads each), DC_TEST_TIMEOUT_S (per
# binary), DC_STEPS (comma list of step names or prefixes to run, e.g. "device,selfcheck,bench:"),
# DC_TESTS (comma list of test-binary ids or parts, e.g. "splat_,kernel_runner"), DC_TIME_SCALE
# (multiplies the bench limits), DC_DEVICE (device-name substring; device NVIDIA, local llvmpipe),
# DC_WORK (unpack folder), DC_KEEP=1 (keep the local one).
# Pack: DC_STRIP=all (drop symbols too; default keeps them for readable backtraces), DC_XZ=-9.
# The Python beside it: device_check_pack.py (collect the binaries), device_check_plan.py (the
# steps and their limits), device_check.py (the step runner). docs/device-check.md says how the
# pieces fit (paths baked into the binaries, the 64 MiB limit, what cannot travel) and how to
# read the results.
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
root="$(cd "$here/.." && pwd -P)"
pack_dir="$root/.device"

die() { echo "device_check: $*" >&2; exit 1; }

# The Debian packages that travel: the loader set of the device README's `.gl` recipe, the
# Khronos validation layer, vulkaninfo with the X11/Wayland client libraries it links, and xz
# for a machine without one.
GL_DEBS=(libvulkan1 libegl1 libglvnd0 libopengl0 libgl1 libglx0 libgles2)
LAYER_DEBS=(vulkan-validationlayers)
TOOL_DEBS=(vulkan-tools libwayland-client0 libx11-6 libxcb1 libxau6 libxdmcp6 libbsd0 libmd0 libffi8 xz-utils liblzma5)
# What travels besides .device/ (tracked and untracked-not-ignored files) plus .device/ must
# stay under the device tool's 64 MiB.
TREE_LIMIT=$((64 * 1024 * 1024))

fetch_debs() {
    local dir="$pack_dir/debs" missing=() p
    mkdir -p "$dir"
    for p in "${GL_DEBS[@]}" "${LAYER_DEBS[@]}" "${TOOL_DEBS[@]}"; do
        compgen -G "$dir/${p}_*_amd64.deb" >/dev/null || missing+=("$p")
    done
    [ "${#missing[@]}" -eq 0 ] && return 0
    command -v apt-get >/dev/null || die "apt-get is needed to fetch ${missing[*]} (Debian packages)"
    # The device README's recipe: amd64 package lists of their own, whatever this machine is.
    local lists=/tmp/texavatars-devcheck-apt-amd64
    local o=(-oAPT::Architecture=amd64 -oAPT::Architectures=amd64 "-oDir::State::Lists=$lists")
    mkdir -p "$lists/partial"
    echo "fetching ${missing[*]} ..."
    apt-get "${o[@]}" update -qq >/dev/null
    (cd "$dir" && apt-get "${o[@]}" download -q "${missing[@]}" 2>&1 | grep -Ev '^(Get:|Fetched|W: Download is performed unsandboxed)' || true)
    for p in "${missing[@]}"; do
        compgen -G "$dir/${p}_*_amd64.deb" >/dev/null || die "could not download the package $p"
    done
}

cmd_pack() {
    local build=1
    [ "${1:-}" = "--no-build" ] && build=0
    command -v cargo >/dev/null || die "cargo is needed to pack"
    command -v xz >/dev/null || die "xz is needed to pack (apt-get install xz-utils)"
    # The device machine is x86-64 and has no toolchain: binaries built elsewhere would not run.
    [ "$(uname -m)" = x86_64 ] || die "this machine is $(uname -m); the device is x86-64: pack on an x86-64 machine"
    cd "$root"
    # Cargo's messages stay with the build (they would travel inside .device/).
    local cargo_log="${CARGO_TARGET_DIR:-$root/target}/device-check"
    mkdir -p "$cargo_log" "$pack_dir"
    # Cargo's own list of what it built: every test binary (lib and bin unit tests, tests/),
    # every bench and the CLI, with the package each belongs to.
    if [ "$build" = 1 ]; then
        echo "building the release CLI, test and bench binaries (cargo, release) ..."
        # The CLI as the workspace's test pass builds it (batch_cli's `texavatars`, the same file):
        # `cargo build -p texavatars-cli` would select other features and build it a second time.
        cargo test --release --workspace --test batch_cli --no-run --message-format=json-render-diagnostics \
            >"$cargo_log/cli.json"
        cargo test --release --workspace --all-targets --no-run --message-format=json-render-diagnostics \
            >"$cargo_log/tests.json"
        cargo bench --workspace --no-run --message-format=json-render-diagnostics >"$cargo_log/benches.json"
    fi
    for f in cli tests benches; do
        [ -s "$cargo_log/$f.json" ] || die "no cargo output in $cargo_log/$f.json: run pack without --no-build"
    done
    fetch_debs
    local stage="$pack_dir/stage"
    rm -rf "$stage"
    mkdir -p "$stage/bin"
    python3 "$here/device_check_pack.py" --root "$root" --stage "$stage" \
        --strip "${DC_STRIP:-debug}" "$cargo_log"/{cli,tests,benches}.json
    cp "$stage/manifest.json" "$pack_dir/manifest.json"
    echo "compressing $(du -sh "$stage" | cut -f1) of binaries (xz ${DC_XZ:--9}; minutes on 2 cores) ..."
    rm -f "$pack_dir/payload.tar.xz"
    tar -C "$stage" -cf - . | xz "${DC_XZ:--9}" -T1 >"$pack_dir/payload.tar.xz.tmp"
    mv "$pack_dir/payload.tar.xz.tmp" "$pack_dir/payload.tar.xz"
    rm -rf "$stage"
    # Size of what one device call sends: tracked + untracked-not-ignored files, plus .device/.
    local tree pk total
    tree=$(git ls-files -z -co --exclude-standard | xargs -0 stat -c %s 2>/dev/null | awk '{s+=$1} END {print s+0}')
    pk=$(find "$pack_dir" -type f -printf '%s\n' | awk '{s+=$1} END {print s+0}')
    total=$((tree + pk))
    printf 'payload %s, packages %s, working tree %s: %s of the 64 MiB limit\n' \
        "$(du -h "$pack_dir/payload.tar.xz" | cut -f1)" "$(du -ch "$pack_dir"/debs/*.deb | tail -1 | cut -f1)" \
        "$(numfmt --to=iec "$tree")" "$(numfmt --to=iec "$total")"
    [ "$total" -lt "$TREE_LIMIT" ] || die "what would travel ($total bytes) is over the device tool's 64 MiB"
    local sent
    sent="$(git rev-parse --path-format=absolute --git-common-dir 2>/dev/null | sed 's#/\.git$##')"
    if [ -n "$sent" ] && [ "$sent" != "$root" ]; then
        echo "note: the device tool sends the session's own checkout ($sent), not this worktree;"
        echo "      pack there (after merging), or copy .device/ there, before the call."
    fi
    git check-ignore -q "$pack_dir" || echo "warning: .device/ is not ignored here; it would travel (and show in git status)"
    cat <<EOF

Packed into .device/ ($(numfmt --to=iec "$pk")). Now make ONE device call (no kind: an H100; the
whole run stays under DC_BUDGET_S=420 s, the timeout leaves a minute for start and unpack):

  run  command:   bash scripts/device_check.sh run
       carry:     [".device"]
       timeout_s: 480

Results: \$OUT/summary.txt (also printed last), summary.json, benches.json, logs.tar.gz.
EOF
}

# Unpacks the payload and the packages into $work and sets the loader, layer and ICD variables;
# then hands over to the step runner.
cmd_run() {
    local mode="$1"
    shift
    local smoke=0
    for a in "$@"; do
        case "$a" in
            --smoke) smoke=1 ;;
            *) die "unknown argument $a" ;;
        esac
    done
    local started
    started=$(date +%s.%N)
    cd "$root"
    [ -f "$pack_dir/manifest.json" ] && [ -f "$pack_dir/payload.tar.xz" ] \
        || die "nothing packed in $pack_dir: run scripts/device_check.sh pack first (and carry .device)"
    local out="${OUT:-}"
    if [ -z "$out" ]; then
        [ "$mode" = device ] && die "\$OUT is not set (the device tool sets it)"
        out="$root/target/device-check-local"
    fi
    mkdir -p "$out"
    local work="${DC_WORK:-}"
    if [ -z "$work" ]; then
        if [ "$mode" = device ]; then work=/tmp/texavatars-devcheck; else work="$(mktemp -d /tmp/texavatars-devcheck-local.XXXXXX)"; fi
    fi
    # Only ever a folder of ours is emptied (DC_WORK may name anything).
    if [ -e "$work" ] && [ -n "$(ls -A "$work" 2>/dev/null)" ] && [ ! -e "$work/.texavatars-devcheck" ]; then
        die "DC_WORK=$work is not empty and not a folder of this script's"
    fi
    rm -rf "$work"
    mkdir -p "$work"/{payload,vk,tools,layers}
    : >"$work/.texavatars-devcheck"
    local setup_log="$work/setup.log"
    : >"$setup_log"
    # The step runner prints these and puts them in the summary.
    note() { echo "$*" >>"$setup_log"; }
    echo "device_check: setting up in $work ..."

    # Debian packages, each into a prefix of its own (never over / except the README's recipe
    # below): tools/ holds what only vulkaninfo and the unpacking need, so its older libraries
    # never shadow the machine's own for anything else.
    local deb p
    for p in "${LAYER_DEBS[@]}" "${GL_DEBS[@]}"; do
        for deb in "$pack_dir"/debs/"${p}"_*_amd64.deb; do dpkg -x "$deb" "$work/vk"; done
    done
    for p in "${TOOL_DEBS[@]}"; do
        for deb in "$pack_dir"/debs/"${p}"_*_amd64.deb; do dpkg -x "$deb" "$work/tools"; done
    done
    local tools_lib="$work/tools/usr/lib/x86_64-linux-gnu:$work/tools/lib/x86_64-linux-gnu"

    # The binaries: xz here if the machine has it, else the carried one, else Python's lzma.
    local payload="$pack_dir/payload.tar.xz"
    if command -v xz >/dev/null; then
        xz -dc "$payload" | tar -C "$work/payload" -xf -
    elif [ -x "$work/tools/usr/bin/xz" ]; then
        LD_LIBRARY_PATH="$tools_lib" "$work/tools/usr/bin/xz" -dc "$payload" | tar -C "$work/payload" -xf -
    else
        python3 -c 'import sys, tarfile; tarfile.open(sys.argv[1], "r:xz").extractall(sys.argv[2])' "$payload" "$work/payload"
    fi
    note "unpacked $(find "$work/payload/bin" -type f | wc -l) binaries into $work/payload in $(awk "BEGIN {printf \"%.1f\", $(date +%s.%N) - $started}") s"

    # The loader. On the device: the README's `.gl` recipe (into /, then ldconfig) when the
    # machine has no libvulkan; here: the carried loader from its own prefix (nothing over /).
    local vk_lib="$work/vk/usr/lib/x86_64-linux-gnu"
    # (Through a file: with pipefail, `grep -q` closing the pipe early would read as "absent".)
    ldconfig -p >"$work/ldconfig.txt" 2>/dev/null || true
    if [ "$mode" = device ]; then
        if ! grep -q 'libvulkan\.so\.1' "$work/ldconfig.txt"; then
            for p in "${GL_DEBS[@]}"; do
                for deb in "$pack_dir"/debs/"${p}"_*_amd64.deb; do dpkg -x "$deb" /; done
            done
            ldconfig
            note "loader: the carried libvulkan1 and GL libraries unpacked over / (device README recipe)"
        else
            note "loader: the machine's own ($(grep -m1 'libvulkan\.so\.1' "$work/ldconfig.txt" | sed 's/.*=> //'))"
        fi
    else
        export LD_LIBRARY_PATH="$vk_lib${LD_LIBRARY_PATH:+:$LD_LIBRARY_PATH}"
        note "loader: the carried libvulkan1 from $vk_lib (LD_LIBRARY_PATH)"
    fi

    # The validation layer: the carried one only (VK_LAYER_PATH replaces the search path), its
    # manifest rewritten to name the library by absolute path, so no other copy can load.
    local layer_json="$work/vk/usr/share/vulkan/explicit_layer.d/VkLayer_khronos_validation.json"
    [ -f "$layer_json" ] || die "the vulkan-validationlayers package has no $layer_json"
    sed "s#\"library_path\": *\"[^\"]*\"#\"library_path\": \"$vk_lib/libVkLayer_khronos_validation.so\"#" \
        "$layer_json" >"$work/layers/VkLayer_khronos_validation.json"
    export VK_LAYER_PATH="$work/layers"
    unset VK_ADD_LAYER_PATH VK_INSTANCE_LAYERS VK_LOADER_LAYERS_ENABLE VK_LOADER_LAYERS_DISABLE
    note "validation layer: $vk_lib/libVkLayer_khronos_validation.so (VK_LAYER_PATH=$VK_LAYER_PATH)"

    # The driver: exactly one ICD manifest, so the loader cannot fall back to another device
    # (lavapipe, were it installed there). Device: NVIDIA's; here: lavapipe's.
    local icd="" c
    if [ "$mode" = device ]; then
        for c in "${VK_DRIVER_FILES:-}" /usr/local/nvidia/share/vulkan/icd.d/nvidia_icd.json \
            /usr/share/vulkan/icd.d/nvidia_icd.json /etc/vulkan/icd.d/nvidia_icd.json \
            /usr/local/share/vulkan/icd.d/nvidia_icd.json; do
            [ -n "$c" ] && [ -f "$c" ] && { icd="$c"; break; }
        done
        if [ -z "$icd" ]; then
            icd="$(find /usr /etc /opt -maxdepth 7 -name 'nvidia_icd*.json' 2>/dev/null | head -1 || true)"
        fi
        if [ -z "$icd" ]; then
            # No manifest, but the driver's library is there: a manifest of our own for it.
            local glx
            glx="$(grep -m1 -o '/[^ ]*/libGLX_nvidia\.so\.0$' "$work/ldconfig.txt" || true)"
            [ -z "$glx" ] && [ -f /usr/local/nvidia/lib64/libGLX_nvidia.so.0 ] && glx=/usr/local/nvidia/lib64/libGLX_nvidia.so.0
            if [ -n "$glx" ]; then
                icd="$work/nvidia_icd.json"
                printf '{"file_format_version": "1.0.0", "ICD": {"library_path": "%s", "api_version": "1.3.0"}}\n' "$glx" >"$icd"
                note "driver: no NVIDIA ICD manifest on this machine; wrote $icd for $glx"
            fi
        fi
        c=/usr/local/nvidia/share/glvnd/egl_vendor.d/10_nvidia.json
        [ -f "$c" ] && export __EGL_VENDOR_LIBRARY_FILENAMES="$c"
        for c in /usr/local/nvidia/lib64 /usr/local/nvidia/lib; do
            [ -d "$c" ] && case ":${LD_LIBRARY_PATH:-}:" in *":$c:"*) ;; *) export LD_LIBRARY_PATH="${LD_LIBRARY_PATH:+$LD_LIBRARY_PATH:}$c" ;; esac
        done
    else
        # A rehearsal of the device run: every per-device choice (load path, tiles, rows, tile
        # write, FLAME tables) as the GPU will make it, unless the caller says otherwise.
        export TEXAVATARS_DEVICE_PROFILE="${TEXAVATARS_DEVICE_PROFILE:-gpu}"
        note "profile: TEXAVATARS_DEVICE_PROFILE=$TEXAVATARS_DEVICE_PROFILE"
        for c in "${VK_DRIVER_FILES:-}" /usr/share/vulkan/icd.d/lvp_icd.x86_64.json /etc/vulkan/icd.d/lvp_icd.x86_64.json; do
            [ -n "$c" ] && [ -f "$c" ] && { icd="$c"; break; }
        done
    fi
    if [ -n "$icd" ]; then
        export VK_DRIVER_FILES="$icd" VK_ICD_FILENAMES="$icd"
        note "driver: $icd (VK_DRIVER_FILES, the only one): $(tr -d '\n ' <"$icd" | head -c 300)"
    else
        note "driver: NO ICD manifest found; the loader searches its default folders"
    fi

    export DC_TOOLS_LIB="$tools_lib" DC_TOOLS_BIN="$work/tools/usr/bin"
    export DC_SETUP_LOG="$setup_log" DC_STARTED="$started"
    local py_args=(run --mode "$mode" --root "$root" --payload "$work/payload" --work "$work" --out "$out")
    [ "$smoke" = 1 ] && py_args+=(--smoke)
    local rc=0
    python3 "$here/device_check.py" "${py_args[@]}" || rc=$?
    # A local run leaves nothing behind in /tmp; the device machine is handed back anyway.
    if [ "$mode" = local ] && [ -z "${DC_WORK:-}" ] && [ "${DC_KEEP:-0}" != 1 ]; then rm -rf "$work"; fi
    return "$rc"
}

case "${1:-}" in
    pack) shift; cmd_pack "$@" ;;
    run) shift; cmd_run device "$@" ;;
    --local) shift; cmd_run local "$@" ;;
    plan) python3 "$here/device_check_plan.py" "$pack_dir/manifest.json" ;;
    *) sed -n '2,/^set -euo/p' "$0" | sed '$d; s/^# \{0,1\}//'; exit 2 ;;
esac
