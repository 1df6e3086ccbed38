#!/usr/bin/env bash
# The main job. For now: the self-check — lists the Vulkan device, runs every engine kernel
# against its CPU reference and prints the GPU profile table. Extra arguments go to
# `texavatars selfcheck`.
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/provision.sh
exec cargo run --release --quiet -p texavatars -- selfcheck "$@"
