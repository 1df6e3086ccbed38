#!/usr/bin/env bash
# Installs the C ABI of the TexAvatars runtime (crate capi/) for C and C++ hosts:
#
#   scripts/install_capi.sh [--lib FILE] [PREFIX]        (PREFIX defaults to /usr/local)
#
#   PREFIX/lib/libtexavatars_capi.so.X.Y.Z               the library (SONAME libtexavatars_capi.so.X)
#   PREFIX/lib/libtexavatars_capi.so.X -> .so.X.Y.Z      what ld.so loads (the SONAME)
#   PREFIX/lib/libtexavatars_capi.so   -> .so.X          what `-ltexavatars_capi` links
#   PREFIX/include/texavatars.h
#   PREFIX/lib/pkgconfig/texavatars.pc                   `pkg-config --cflags --libs texavatars`
#
# It builds the library in release first (`cargo build --release -p texavatars-capi`, in the
# target directory cargo uses, CARGO_TARGET_DIR included); --lib FILE installs an already
# built library instead (the crate's tests do: they install the library `cargo test` built
# rather than rebuild it, with other features, over the file the other tests load).
# DESTDIR, when set, is prepended to every installed path but not to the paths written into
# texavatars.pc (for packaging). The host links -lvulkan itself: the library reaches Vulkan only
# through the vkGetInstanceProcAddr the host passes to txav_context_create.
set -euo pipefail
cd "$(dirname "$0")/.."

lib=""
while [ $# -gt 0 ]; do
    case "$1" in
        --lib) [ $# -ge 2 ] || { echo "error: --lib needs a file" >&2; exit 2; }; lib="$2"; shift 2 ;;
        -h|--help) sed -n '2,18p' "$0" | sed 's/^# \{0,1\}//'; exit 0 ;;
        -*) echo "error: unknown option $1 (usage: scripts/install_capi.sh [--lib FILE] [PREFIX])" >&2; exit 2 ;;
        *) break ;;
    esac
done
[ $# -le 1 ] || { echo "usage: scripts/install_capi.sh [--lib FILE] [PREFIX]" >&2; exit 2; }
prefix="${1:-/usr/local}"
case "$prefix" in
    /*) ;;
    *) echo "error: PREFIX must be an absolute path (it is written into texavatars.pc): $prefix" >&2; exit 2 ;;
esac
prefix="${prefix%/}"
[ -n "$prefix" ] || prefix=/
if [ "$(uname -s)" != Linux ]; then
    echo "error: this installs the ELF shared library and its SONAME symlinks (Linux only)" >&2
    exit 1
fi

# One `cargo metadata` call: the version (for the file name and the .pc) and the target dir.
metadata="$(cargo metadata --format-version 1 --no-deps --offline)"
version="$(grep -o '"name":"texavatars-capi","version":"[^"]*"' <<<"$metadata" | head -n1 | cut -d'"' -f8)"
[ -n "$version" ] || { echo "error: cargo metadata does not list the package texavatars-capi" >&2; exit 1; }
major="${version%%.*}"
soname="libtexavatars_capi.so.$major"

if [ -z "$lib" ]; then
    target_dir="$(grep -o '"target_directory":"[^"]*"' <<<"$metadata" | head -n1 | cut -d'"' -f4)"
    cargo build --release -p texavatars-capi --lib
    lib="$target_dir/release/libtexavatars_capi.so"
fi
[ -f "$lib" ] || { echo "error: no library at $lib" >&2; exit 1; }
# A library built before capi/build.rs set the SONAME would install under names ld.so never
# asks for: hosts would link the unversioned name and fail to start once it is removed.
if command -v readelf >/dev/null; then
    readelf -d "$lib" | grep -F "Library soname: [$soname]" >/dev/null || {
        echo "error: $lib has no SONAME $soname (rebuild it: cargo build --release -p texavatars-capi)" >&2
        exit 1
    }
fi

libdir="$prefix/lib"
includedir="$prefix/include"
dest="${DESTDIR:-}"
install -d "$dest$libdir/pkgconfig" "$dest$includedir"
install -m 0755 "$lib" "$dest$libdir/libtexavatars_capi.so.$version"
ln -sfn "libtexavatars_capi.so.$version" "$dest$libdir/$soname"
ln -sfn "$soname" "$dest$libdir/libtexavatars_capi.so"
install -m 0644 capi/include/texavatars.h "$dest$includedir/texavatars.h"
pc="$(mktemp)"
trap 'rm -f "$pc"' EXIT
cat >"$pc" <<EOF
prefix=$prefix
libdir=\${prefix}/lib
includedir=\${prefix}/include

Name: texavatars
Description: C ABI of the TexAvatars runtime: render Gaussian head avatars into a host's Vulkan command buffer
Version: $version
Libs: -L\${libdir} -ltexavatars_capi
Cflags: -I\${includedir}
EOF
install -m 0644 "$pc" "$dest$libdir/pkgconfig/texavatars.pc"

echo "installed texavatars $version ($soname) under $dest$prefix"
# ld.so finds a new library in a system directory only after its cache is rebuilt.
if [ -z "$dest" ] && [ "$(id -u)" = 0 ] && { [ "$prefix" = /usr/local ] || [ "$prefix" = /usr ]; } \
    && command -v ldconfig >/dev/null; then
    ldconfig
elif [ -z "$dest" ]; then
    echo "note: hosts find $libdir at run time through -Wl,-rpath,$libdir, LD_LIBRARY_PATH or ldconfig"
fi
