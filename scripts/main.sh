#!/usr/bin/env bash
# The main job: `texavatars demo` — generates the built-in synthetic head dataset, trains the
# small preset, evaluates the held-out camera and expressions, writes renders, the loss curve,
# a ground truth | render | error sheet and the GPU profile into demo/, and prints a metrics
# table (about 10 minutes on lavapipe with 2 CPU cores). Extra arguments go to
# `texavatars demo` (e.g. --out DIR, --iterations N). `scripts/main.sh selfcheck [...]` runs
# the kernel self-check instead.
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/provision.sh
if [ "${1:-}" = "selfcheck" ]; then
    shift
    exec cargo run --release --quiet -p texavatars -- selfcheck "$@"
fi
exec cargo run --release --quiet -p texavatars -- demo "$@"
