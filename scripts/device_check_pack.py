#!/usr/bin/env python3
"""`scripts/device_check.sh pack`, its collecting half: cargo's build messages -> the stripped
binaries in the stage folder, and manifest.json beside them (where they were built, each one's
package, kind, folder and role, checksums of the files they read at run time). Standard library
only.

  device_check_pack.py --root R --stage DIR [--strip debug|all] CARGO_JSON...
"""

import argparse
import datetime
import hashlib
import json
import os
import shutil
import subprocess
import sys

# Files the test binaries read at run time through paths baked in at build time
# (env!("CARGO_MANIFEST_DIR")): checked against the build's checksums on the device.
RUNTIME_FILES = ["tests/reference", "trainer/tests/reference", "scripts/convert_vgg16.py"]


def cargo_artifacts(paths):
    """(kind, name, package, manifest_dir, executable, is_test) from cargo's JSON messages."""
    seen = {}
    for path in paths:
        with open(path) as f:
            for line in f:
                line = line.strip()
                if not line.startswith("{"):
                    continue
                m = json.loads(line)
                if m.get("reason") != "compiler-artifact" or not m.get("executable"):
                    continue
                kinds = m["target"]["kind"]
                if "example" in kinds:
                    continue  # built by cargo test, never run by it
                pkg = package_name(m["package_id"])
                seen[m["executable"]] = {
                    "kind": kinds[0],
                    "name": m["target"]["name"],
                    "package": pkg,
                    "manifest_dir": os.path.dirname(m["manifest_path"]),
                    "executable": m["executable"],
                    "test": bool(m["profile"]["test"]),
                }
    return list(seen.values())


def package_name(package_id):
    """The package's name from a cargo package id: `path+file:///…/tests#texavatars-tests@0.1.0`,
    `path+file:///…/xtask#0.1.0` (name = folder) or the older `name 0.1.0 (path+file:///…)`."""
    if "#" in package_id:
        url, frag = package_id.split("#", 1)
        return frag.split("@", 1)[0] if "@" in frag else url.rstrip("/").rsplit("/", 1)[-1]
    return package_id.split(" ", 1)[0]


def sha256(path):
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def runtime_checksums(root):
    sums = {}
    for rel in RUNTIME_FILES:
        full = os.path.join(root, rel)
        if os.path.isfile(full):
            sums[rel] = sha256(full)
        for dirpath, _, files in os.walk(full):
            for name in sorted(files):
                p = os.path.join(dirpath, name)
                sums[os.path.relpath(p, root)] = sha256(p)
    return sums


def git(root, *args):
    try:
        return subprocess.run(["git", "-C", root, *args], capture_output=True, text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return None


def cmd_collect(a):
    arts = cargo_artifacts(a.cargo_json)
    root = os.path.realpath(a.root)
    cli = [x for x in arts if x["kind"] == "bin" and x["name"] == "texavatars" and not x["test"]]
    if len(cli) != 1:
        sys.exit("collect: cargo built no release `texavatars` binary")
    target_dir = os.path.dirname(os.path.dirname(cli[0]["executable"]))
    binaries = []
    for x in sorted(arts, key=lambda x: (x["package"], x["kind"], x["name"])):
        if x is cli[0]:
            role = "cli"
        elif x["kind"] == "bench":
            role = "bench"
        elif x["test"]:
            role = "test"
        else:
            continue
        file = "bin/" + os.path.basename(x["executable"])
        dest = os.path.join(a.stage, file)
        strip = ["strip", "--strip-all" if a.strip == "all" else "--strip-debug", "-o", dest, x["executable"]]
        if subprocess.run(strip, stderr=subprocess.DEVNULL).returncode != 0:
            shutil.copy2(x["executable"], dest)
        rel_dir = os.path.relpath(os.path.realpath(x["manifest_dir"]), root)
        # Unique per package: a test and a bench may share a name (trainer's `dataset`), and the
        # CLI's own unit tests are another binary of the same target.
        label = x["name"] if role == "test" and x["kind"] == "test" else f"{'cli' if role == 'cli' else x['kind']}:{x['name']}"
        binaries.append(
            {
                "id": f"{x['package']}/{label}",
                "role": role,
                "package": x["package"],
                "kind": x["kind"],
                "name": x["name"],
                "package_dir": rel_dir,
                "file": file,
                "built_at": x["executable"],
                "bytes": os.path.getsize(dest),
            }
        )
    ids = [b["id"] for b in binaries]
    dup = sorted({i for i in ids if ids.count(i) > 1})
    if dup:
        sys.exit(f"collect: two binaries share an id: {dup}")
    status = git(root, "status", "--porcelain", "--untracked-files=no")
    manifest = {
        "format": 1,
        "packed": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        "git_commit": git(root, "rev-parse", "HEAD"),
        "git_dirty": bool(status),
        "build_root": root,
        "target_dir": target_dir,
        "binaries": binaries,
        "runtime_files": runtime_checksums(root),
    }
    with open(os.path.join(a.stage, "manifest.json"), "w") as f:
        json.dump(manifest, f, indent=1)
    roles = {r: sum(b["role"] == r for b in binaries) for r in ("cli", "test", "bench")}
    print(
        f"collected {roles['test']} test binaries, {roles['bench']} benches and the CLI "
        f"({sum(b['bytes'] for b in binaries) / 2**20:.0f} MiB stripped)"
    )


def main():
    ap = argparse.ArgumentParser(description="collect the binaries cargo built into a device_check pack")
    ap.add_argument("--root", required=True)
    ap.add_argument("--stage", required=True)
    ap.add_argument("--strip", choices=["debug", "all"], default="debug")
    ap.add_argument("cargo_json", nargs="+")
    cmd_collect(ap.parse_args())


if __name__ == "__main__":
    main()
