#!/usr/bin/env python3
"""The step runner of scripts/device_check.sh (`run` and `--local`): the steps that
device_check_plan.py lists, each under its limit and all under the run's budget, into $OUT.
Standard library only: it runs on the device machine's Python as well as here.

  device_check.py run --mode device|local --root R --payload DIR --work DIR --out DIR [--smoke]

The run's results, at most 8 files and 2 folders down as the device tool returns them:
  summary.json   every step: status (ok, fail, timeout, crash, skipped), seconds, log, detail;
                 per test binary: passed/failed/ignored counts and the failing tests
  summary.txt    the same for people, with each benchmark's own printed tables
  benches.json   every benchmark's JSON report, by name
  logs.tar.gz    every log, the raw reports, the self-check's trace
All four are rewritten after each step, so a run cut off by the tool's timeout still returns
what it finished.
"""

import argparse
import concurrent.futures
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import tarfile
import threading
import time

sys.dont_write_bytecode = True  # no __pycache__ in scripts/ (it would travel with the tree)
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from device_check_pack import sha256  # noqa: E402
from device_check_plan import (  # noqa: E402
    C_HOST_TESTS, SMOKE_TESTS, VGG16_BENCHES, VGG16_TESTS, WINDOW_TESTS, ordered_tests, plan)


def now():
    return time.monotonic()


class Runner:
    def __init__(self, a):
        self.a = a
        self.mode = a.mode
        self.smoke = a.smoke
        self.root = os.path.realpath(a.root)
        self.payload = a.payload
        with open(os.path.join(a.payload, "manifest.json")) as f:
            self.manifest = json.load(f)
        self.d, self.steps = plan(self.manifest, self.mode, self.smoke)
        started = float(os.environ.get("DC_STARTED", "0") or 0)
        # The budget counts from the shell script's start (unpacking included).
        self.t0 = now() - (max(0.0, time.time() - started) if started else 0.0)
        self.deadline = self.t0 + self.d["budget"]
        self.work = a.work
        self.logs = os.path.join(a.work, "logs")
        self.bench_out = os.path.join(self.logs, "bench")
        os.makedirs(os.path.join(self.logs, "tests"), exist_ok=True)
        os.makedirs(self.bench_out, exist_ok=True)
        self.out = a.out
        os.makedirs(self.out, exist_ok=True)
        self.notes = []
        self.results = []
        self.bench_reports = {}
        self.bench_tables = []
        self.selected_device = None
        self.gate = None  # reason the GPU steps are skipped, once known
        self.current = None  # the step under way: name, start, and (tests) the binaries done so far
        self.lock = threading.Lock()
        self.children = set()  # running process groups, ended if the run itself is stopped
        self.bins = {b["id"]: b for b in self.manifest["binaries"]}
        self.vgg16 = self.find_vgg16()

    # -- environment ------------------------------------------------------------------------

    def find_vgg16(self):
        p = os.environ.get("TEXAVATARS_VGG16")
        if not p:
            cache = os.environ.get("TEXAVATARS_CACHE") or os.path.join(
                os.environ.get("XDG_CACHE_HOME") or os.path.join(os.environ.get("HOME", "/"), ".cache"), "texavatars"
            )
            p = os.path.join(cache, "vgg16", "vgg16.safetensors")
        return p if os.path.isfile(p) else None

    def fix_paths(self):
        """Recreates the paths the binaries had baked in at build time: the checkout
        (CARGO_MANIFEST_DIR of each crate), the CLI (CARGO_BIN_EXE_texavatars) and the
        target's tmp folder (CARGO_TARGET_TMPDIR)."""
        m = self.manifest
        br = m["build_root"]
        if os.path.lexists(br):
            try:
                same = os.path.samefile(br, self.root)
            except OSError:
                same = False
            if same:
                self.notes.append(f"source paths: built in {br}, which is this checkout")
            else:
                self.notes.append(f"WARNING: built in {br}, which exists here and is not this checkout ({self.root}): "
                                  "tests read reference files from there")
        else:
            os.makedirs(os.path.dirname(br), exist_ok=True)
            os.symlink(self.root, br)
            self.notes.append(f"source paths: {br} -> {self.root} (symbolic link; the binaries were built there)")
        bad = []
        for rel, want in m["runtime_files"].items():
            p = os.path.join(br, rel)
            if not os.path.isfile(p) or sha256(p) != want:
                bad.append(rel)
        if bad:
            self.notes.append(f"WARNING: {len(bad)} file(s) read at run time differ from the build's: {', '.join(bad[:6])}"
                              " (pack in the checkout that travels, at the commit it sends)")
        cli = [b for b in m["binaries"] if b["role"] == "cli"][0]
        baked = cli["built_at"]
        if not os.path.exists(baked):
            os.makedirs(os.path.dirname(baked), exist_ok=True)
            shutil.copy2(os.path.join(self.payload, cli["file"]), baked)
            self.notes.append(f"CLI: copied to {baked} (CARGO_BIN_EXE_texavatars of the CLI tests)")
        else:
            self.notes.append(f"CLI: {baked} exists (the build's own) and the CLI tests use it")
        os.makedirs(os.path.join(m["target_dir"], "tmp"), exist_ok=True)
        if self.vgg16:
            self.notes.append(f"VGG16 weights: {self.vgg16}")
        else:
            n = sum(len(v) for v in VGG16_TESTS.values())
            self.notes.append(
                f"VGG16 weights absent (58.9 MB, more than a device call carries): {n} tests and bench:perceptual "
                "are SKIPPED, by name (listed under each binary)"
            )

    def base_env(self):
        env = dict(os.environ)
        env["TEXAVATARS_DEVICE"] = self.d["device"]
        env["RUST_BACKTRACE"] = "1"
        env.pop("TEXAVATARS_GPU_AV", None)
        return env

    # -- bookkeeping ------------------------------------------------------------------------

    def remaining(self):
        return self.deadline - now()

    def record(self, result):
        with self.lock:
            self.results.append(result)
            self.write_outputs()
        status = result["status"].upper() if result["status"] not in ("ok", "skipped") else result["status"]
        print(f"[{now() - self.t0:6.1f} s] {result['name']:<20} {status:<8} {result.get('seconds', 0):7.1f} s  "
              f"{result.get('detail', '')}", flush=True)

    def run_proc(self, argv, log, timeout, cwd=None, env=None):
        """Runs argv into log (stdout and stderr) with a timeout that kills its whole process
        group; returns (status, seconds, returncode, output)."""
        t = now()
        with open(log, "wb") as f:
            f.write(("$ " + " ".join(argv) + "\n").encode())
            f.flush()
            try:
                p = subprocess.Popen(argv, stdout=f, stderr=subprocess.STDOUT, cwd=cwd, env=env, start_new_session=True)
            except OSError as e:
                f.write(f"cannot start: {e}\n".encode())
                return "fail", now() - t, None
            self.children.add(p.pid)
            try:
                rc = p.wait(timeout=max(1.0, timeout))
            except subprocess.TimeoutExpired:
                for sig in (signal.SIGTERM, signal.SIGKILL):
                    try:
                        os.killpg(p.pid, sig)
                    except ProcessLookupError:
                        pass
                    try:
                        p.wait(timeout=5)
                        break
                    except subprocess.TimeoutExpired:
                        continue
                f.write(f"\n[device_check: killed after {timeout:.0f} s]\n".encode())
                return "timeout", now() - t, None
            finally:
                self.children.discard(p.pid)
        if rc == 0:
            status = "ok"
        elif rc < 0:
            status = "crash"
        else:
            status = "fail"
        return status, now() - t, rc

    def allowed(self, timeout, minimum=10.0):
        """Seconds a step may take now, or None if the budget cannot hold its minimum."""
        left = self.remaining() - 3.0
        if left < min(minimum, timeout):
            return None
        return min(timeout, left)

    # -- steps -------------------------------------------------------------------------------

    def step_info(self, s):
        log = os.path.join(self.logs, "device.log")
        t = now()
        lines = []

        def sh(title, argv, extra_env=None, timeout=15):
            env = dict(os.environ)
            if extra_env:
                env.update(extra_env)
            try:
                r = subprocess.run(argv, capture_output=True, text=True, timeout=timeout, env=env)
                text = (r.stdout + r.stderr).strip()
                rc = r.returncode
            except (OSError, subprocess.TimeoutExpired) as e:
                text, rc = f"({e})", None
            lines.append(f"== {title} (exit {rc})\n{text}\n")
            return rc, text

        sh("uname", ["uname", "-a"])
        sh("cpus, memory", ["sh", "-c", "nproc; free -g | head -2"])
        if shutil.which("nvidia-smi"):
            # Read-only queries; nothing about the card's settings is changed.
            sh("nvidia-smi -L", ["nvidia-smi", "-L"])
            sh("nvidia-smi --query-gpu", ["nvidia-smi", "--query-gpu=name,driver_version,memory.total,clocks.max.sm,"
                                          "clocks.sm,clocks.mem,power.limit,temperature.gpu,utilization.gpu", "--format=csv"])
        vk_env = {"LD_LIBRARY_PATH": os.environ.get("DC_TOOLS_LIB", "") + ":" + os.environ.get("LD_LIBRARY_PATH", "")}
        vulkaninfo = os.path.join(os.environ.get("DC_TOOLS_BIN", ""), "vulkaninfo")
        rc, text = sh("vulkaninfo --summary", [vulkaninfo, "--summary"], vk_env, timeout=min(20, s["timeout"]))
        sh("environment", ["sh", "-c", "env | grep -E '^(VK_|LD_LIBRARY_PATH|TEXAVATARS_|__EGL)' | sort"])
        with open(log, "w") as f:
            f.write("\n".join(lines))
        names = re.findall(r"deviceName\s*=\s*(.+)", text)
        drivers = re.findall(r"driverInfo\s*=\s*(.+)", text)
        detail = ("vulkaninfo: " + "; ".join(f"{n.strip()} ({d.strip()})" for n, d in zip(names, drivers + [""] * len(names)))
                  if rc == 0 and names else f"vulkaninfo failed (exit {rc}); see the log")
        return {"name": s["name"], "status": "ok" if rc == 0 else "fail", "seconds": now() - t,
                "log": "logs/device.log", "detail": detail, "vulkan_devices": [n.strip() for n in names]}

    def step_selfcheck(self, s, timeout):
        cli = [b for b in self.manifest["binaries"] if b["role"] == "cli"][0]
        log = os.path.join(self.logs, "selfcheck.log")
        env = self.base_env()
        env["TEXAVATARS_VALIDATION"] = "1"
        argv = [os.path.join(self.payload, cli["file"]), "selfcheck", "--trace", os.path.join(self.logs, "selfcheck-trace.json")]
        status, secs, rc = self.run_proc(argv, log, timeout, cwd=self.root, env=env)
        with open(log, errors="replace") as f:
            text = f.read()
        m = re.search(r'using "([^"]+)" \(([^)]*)\)([^\n]*)', text)
        result = {"name": s["name"], "status": status, "seconds": secs, "log": "logs/selfcheck.log", "exit": rc}
        if m:
            self.selected_device = m.group(1)
            result["device"] = m.group(1)
            result["detail"] = f'using "{m.group(1)}" ({m.group(2)}){m.group(3)}'
            if self.d["device"].lower() not in m.group(1).lower():
                self.gate = f'the engine picked "{m.group(1)}", not a "{self.d["device"]}" device'
        else:
            tail = [l for l in text.strip().splitlines() if l.strip()][-1:] or ["no output"]
            result["detail"] = "no device line: " + tail[0][:200]
            if re.search(r"matches none of|found no device|no compute queue|ValidationLayerMissing|validation layer", text):
                self.gate = "no usable device: " + tail[0][:200]
        return result

    def step_bench(self, s, timeout):
        b = self.bins.get(s["binary"])
        result = {"name": s["name"], "binary": s["binary"]}
        if b is None:
            return dict(result, status="skipped", seconds=0, detail="not built")
        if s["binary"] in VGG16_BENCHES and not self.vgg16:
            return dict(result, status="skipped", seconds=0, detail="needs the VGG16 weights, absent here")
        log_name = f"bench-{s['name'].split(':', 1)[-1]}.log"
        log = os.path.join(self.logs, log_name)
        env = self.base_env()
        env.update(s.get("env", {}))
        env["BENCH_OUT_DIR"] = self.bench_out
        argv = [os.path.join(self.payload, b["file"])] + ([] if self.smoke else ["--bench"])
        cwd = os.path.join(self.manifest["build_root"], b["package_dir"])
        before = set(os.listdir(self.bench_out))
        status, secs, rc = self.run_proc(argv, log, timeout, cwd=cwd, env=env)
        result.update(status=status, seconds=secs, log="logs/" + log_name, exit=rc,
                      env=s.get("env", {}), mode="smoke" if self.smoke else "--bench")
        with open(log, errors="replace") as f:
            text = f.read()
        reports = []
        for name in sorted(set(os.listdir(self.bench_out)) - before):
            if name.endswith(".json"):
                try:
                    with open(os.path.join(self.bench_out, name)) as f:
                        self.bench_reports[name[:-5]] = json.load(f)
                    reports.append(name)
                except (OSError, ValueError):
                    pass
        if not reports:
            # The dataset bench prints its report on stdout.
            obj = last_json_object(text)
            if obj is not None:
                key = s["name"].split(":", 1)[-1]
                self.bench_reports[key] = obj
                reports.append(key + " (stdout)")
        result["reports"] = reports
        detail = headline(s["name"], self.bench_reports) or (f"report: {', '.join(reports)}" if reports else "no report")
        if status != "ok":
            last = [l for l in text.strip().splitlines() if l.strip()][-1:] or [""]
            detail += f"; exit {rc}: {last[0][:160]}"
        result["detail"] = detail
        self.bench_tables.append((s["name"], text))
        return result

    def run_test_binary(self, b, deadline, step):
        name = b["id"]
        safe = re.sub(r"[^A-Za-z0-9._-]", "_", name)
        folder = step["name"].replace(":", "-")
        os.makedirs(os.path.join(self.logs, folder), exist_ok=True)
        log = os.path.join(self.logs, folder, safe + ".log")
        res = {"binary": name, "log": f"logs/{folder}/{safe}.log"}
        timeout = min(self.d["test_timeout"], deadline - now())
        if timeout < min(5, self.d["test_timeout"]):
            return dict(res, status="skipped", seconds=0, detail="budget")
        argv = [os.path.join(self.payload, b["file"]), "--test-threads", str(self.d["threads"])]
        argv += step.get("args_for", {}).get(name, [])
        smoke_list = self.smoke and name not in SMOKE_TESTS
        if smoke_list:
            argv.append("--list")
        skipped = [] if self.vgg16 else VGG16_TESTS.get(name, [])
        c_host = C_HOST_TESTS.get(name, [])
        window = WINDOW_TESTS.get(name, [])
        for t in skipped + c_host + window:
            argv += ["--skip", t]
        env = self.base_env()
        env.update(step.get("env", {}))
        cwd = os.path.join(self.manifest["build_root"], b["package_dir"])
        env["CARGO_MANIFEST_DIR"] = cwd  # as cargo sets it when it runs a test binary
        status, secs, rc = self.run_proc(argv, log, timeout, cwd=cwd, env=env)
        with open(log, errors="replace") as f:
            text = f.read()
        res.update(status=status, seconds=round(secs, 2), exit=rc)
        if smoke_list:
            res["listed"] = len(re.findall(r": (?:test|benchmark)$", text, re.M))
            res["detail"] = f"--list only (smoke): {res['listed']} tests"
            return res
        counts = parse_libtest(text)
        res.update(counts)
        if c_host:
            res["skipped_c_host"] = c_host
        if window:
            res["skipped_window"] = window
        if skipped:
            res["skipped_vgg16"] = skipped
            if counts["result"] is not None and counts["filtered"] < len(skipped):
                res["note"] = (f"only {counts['filtered']} of the {len(skipped)} VGG16 skips matched a test: "
                               "VGG16_TESTS names a test that is gone")
        if status == "timeout":
            res["detail"] = (f"stopped at its {self.d['test_timeout']:.0f} s limit" if timeout >= self.d["test_timeout"]
                             else f"stopped at the end of the step's budget ({timeout:.0f} s were left)")
        if status == "ok" and counts.get("result") is None:
            res["status"] = "fail"
            res["detail"] = "exit 0 without a libtest result line"
        if status != "ok" and not self.vgg16 and "VGG16 weights" in text and not skipped:
            res["note"] = "its output mentions the VGG16 weights: a new test that needs them? (VGG16_TESTS)"
        return res

    def step_tests(self, s, timeout):
        t = now()
        deadline = t + timeout
        tests = ordered_tests(self.manifest)
        if "only" in s:
            tests = [b for b in tests if b["id"] in s["only"]]
        # DC_TESTS: a comma list of binary ids or parts of them (e.g. "splat_,kernel_runner").
        picked = [x.strip() for x in os.environ.get("DC_TESTS", "").split(",") if x.strip()]
        if picked:
            tests = [b for b in tests if any(p in b["id"] for p in picked)]
        results = [None] * len(tests)
        with concurrent.futures.ThreadPoolExecutor(max_workers=max(1, self.d["jobs"])) as pool:
            futures = {pool.submit(self.run_test_binary, b, deadline, s): i for i, b in enumerate(tests)}
            for fut in concurrent.futures.as_completed(futures):
                i = futures[fut]
                try:
                    results[i] = fut.result()
                except Exception as e:  # a bug here must not lose the other results
                    results[i] = {"binary": tests[i]["id"], "status": "fail", "seconds": 0, "detail": f"runner error: {e}"}
                r = results[i]
                with self.lock:
                    self.current["binaries"] = [x for x in results if x is not None]
                    self.write_outputs()
                if r["status"] not in ("ok", "skipped") or r.get("failed"):
                    print(f"           {r['binary']}: {r['status']} {r.get('failed_tests', '')}", flush=True)
        by = {}
        for r in results:
            by[r["status"]] = by.get(r["status"], 0) + 1
        passed = sum(r.get("passed", 0) for r in results)
        failed = sum(r.get("failed", 0) for r in results)
        ignored = sum(r.get("ignored", 0) for r in results)
        vgg = sum(len(r.get("skipped_vgg16", [])) for r in results)
        c_host = sum(len(r.get("skipped_c_host", [])) for r in results)
        window = sum(len(r.get("skipped_window", [])) for r in results)
        ok = all(r["status"] == "ok" for r in results)
        status = "ok" if ok else ("fail" if any(r["status"] in ("fail", "crash", "timeout") for r in results) else "partial")
        detail = (f"{len(results)} binaries: " + ", ".join(f"{v} {k}" for k, v in sorted(by.items()))
                  + f"; tests {passed} passed, {failed} failed, {ignored} ignored"
                  + (f", {vgg} skipped (VGG16)" if vgg else "")
                  + (f", {c_host} skipped (C host: no C toolchain travels)" if c_host else "")
                  + (f", {window} skipped (window: no X server travels)" if window else ""))
        listed = [r for r in results if "listed" in r]
        if listed:
            detail += (f" (smoke: {len(results) - len(listed)} binaries run, {len(listed)} only listed their "
                       f"{sum(r['listed'] for r in listed)} tests)")
        return {"name": s["name"], "status": status, "seconds": now() - t, "detail": detail,
                "totals": {"binaries": len(results), "by_status": by, "passed": passed, "failed": failed,
                           "ignored": ignored, "skipped_vgg16": vgg, "skipped_c_host": c_host,
                           "skipped_window": window},
                "binaries": results, "log": f"logs/{s['name'].replace(':', '-')}/", "env": s.get("env", {})}

    def on_signal(self, signum, _frame):
        # The device tool's timeout: end the steps' process groups (each has a session of its
        # own, which the tool would not end), leave what finished in $OUT, then go.
        for pgid in list(self.children):
            try:
                os.killpg(pgid, signal.SIGKILL)
            except ProcessLookupError:
                pass
        self.write_outputs()
        print(f"device_check: stopped by signal {signum}; summary.txt has what finished", flush=True)
        os._exit(128 + signum)

    def run(self):
        signal.signal(signal.SIGTERM, self.on_signal)
        signal.signal(signal.SIGINT, self.on_signal)
        print(f"device_check ({self.mode}{', smoke' if self.smoke else ''}): budget {self.d['budget']:.0f} s, "
              f"device \"{self.d['device']}\", packed {self.manifest['packed']} at {str(self.manifest['git_commit'])[:12]}"
              f"{' (uncommitted changes)' if self.manifest['git_dirty'] else ''}", flush=True)
        self.fix_paths()
        setup_log = os.environ.get("DC_SETUP_LOG")
        if setup_log and os.path.isfile(setup_log):
            shutil.copy(setup_log, os.path.join(self.logs, "setup.log"))
            with open(setup_log) as f:
                self.notes[:0] = [l.strip() for l in f if l.strip()]
        for n in self.notes:
            print("  " + n, flush=True)
        self.write_outputs()
        for s in self.steps:
            if s.get("excluded"):
                continue
            if self.gate and s["type"] != "info":
                self.record({"name": s["name"], "status": "skipped", "seconds": 0, "detail": "not run: " + self.gate})
                continue
            timeout = self.allowed(s["timeout"])
            if timeout is None:
                self.record({"name": s["name"], "status": "skipped", "seconds": 0,
                             "detail": f"budget: {max(0, self.remaining()):.0f} s left"})
                continue
            with self.lock:
                self.current = {"name": s["name"], "started_s": round(now() - self.t0, 1), "timeout_s": round(timeout)}
                self.write_outputs()
            try:
                if s["type"] == "info":
                    r = self.step_info(s)
                elif s["type"] == "selfcheck":
                    r = self.step_selfcheck(s, timeout)
                elif s["type"] == "tests":
                    r = self.step_tests(s, timeout)
                else:
                    r = self.step_bench(s, timeout)
            except Exception as e:  # one broken step must not stop the others
                r = {"name": s["name"], "status": "fail", "seconds": 0, "detail": f"runner error: {e!r}"}
            r["seconds"] = round(r.get("seconds", 0), 2)
            self.current = None
            self.record(r)
        self.write_outputs(final=True)
        print()
        with open(os.path.join(self.out, "summary.txt")) as f:
            text = f.read()
        # The tool's reply carries the output's tail: the summary table, without the tables.
        print(text.split("\n== benchmark output")[0])
        bad = [r for r in self.results if r["status"] not in ("ok", "skipped")]
        return 1 if bad or self.gate else 0

    # -- outputs -----------------------------------------------------------------------------

    def summary(self, final):
        m = self.manifest
        return {
            "format": 1,
            "mode": self.mode,
            "smoke": self.smoke,
            "finished": final,
            "elapsed_s": round(now() - self.t0, 1),
            "budget_s": self.d["budget"],
            "settings": self.d,
            "device": {"wanted": self.d["device"], "selected": self.selected_device,
                       "icd": os.environ.get("VK_DRIVER_FILES"), "layer_path": os.environ.get("VK_LAYER_PATH")},
            "pack": {k: m[k] for k in ("packed", "git_commit", "git_dirty", "build_root", "target_dir")}
            | {"binaries": len(m["binaries"])},
            "vgg16": self.vgg16,
            "notes": self.notes + ([f"GPU steps not run: {self.gate}"] if self.gate else []),
            "steps": self.results,
            "in_progress": self.current,
        }

    def summary_text(self, sm):
        out = [f"texavatars device check ({self.mode}{', smoke' if self.smoke else ''}): "
               f"{sm['device']['selected'] or 'device unknown'}; {sm['elapsed_s']:.0f} s of a {sm['budget_s']:.0f} s budget"
               f"{'' if sm['finished'] else ' (UNFINISHED: cut off)'}",
               f"packed {sm['pack']['packed']} at {str(sm['pack']['git_commit'])[:12]}"
               f"{' + uncommitted changes' if sm['pack']['git_dirty'] else ''}, {sm['pack']['binaries']} binaries"]
        out += ["  " + n for n in sm["notes"]]
        out.append(f"{'step':<20} {'status':<8} {'seconds':>8}  detail")
        for r in sm["steps"]:
            out.append(f"{r['name']:<20} {r['status']:<8} {r['seconds']:>8.1f}  {r.get('detail', '')}")
            cut = [b["binary"] for b in r.get("binaries", []) if b["status"] == "skipped" and b.get("detail") == "budget"]
            if cut:
                out.append(f"    not started (budget): {len(cut)} binaries: {' '.join(cut)}")
            for b in r.get("binaries", []):
                if b["binary"] in cut:
                    continue
                if b["status"] != "ok" or b.get("failed") or b.get("skipped_vgg16"):
                    extra = ""
                    if b.get("failed_tests"):
                        extra += " failed: " + ", ".join(b["failed_tests"][:8])
                    if b.get("skipped_vgg16"):
                        extra += " skipped (VGG16): " + ", ".join(b["skipped_vgg16"])
                    if b.get("detail"):
                        extra += " " + b["detail"]
                    if b.get("note"):
                        extra += " NOTE: " + b["note"]
                    out.append(f"    {b['binary']:<36} {b['status']:<8} {b.get('seconds', 0):>6.1f} s{extra}  [{b.get('log', '')}]")
        cur = sm.get("in_progress")
        if cur:
            done = cur.get("binaries", [])
            out.append(f"{cur['name']:<20} {'CUT OFF':<8} (started at {cur['started_s']} s, allowed {cur['timeout_s']} s; "
                       f"{len(done)} test binaries had finished: "
                       f"{sum(b['status'] == 'ok' for b in done)} ok)")
        listed = {r["name"] for r in sm["steps"]} | ({cur["name"]} if cur else set())
        not_run = [s["name"] for s in self.steps if not s.get("excluded") and s["name"] not in listed]
        if not_run and not sm["finished"]:
            out.append("not reached: " + ", ".join(not_run))
        for name, text in self.bench_tables:
            out.append(f"\n== benchmark output: {name}\n{text.strip()}")
        return "\n".join(out) + "\n"

    def write_outputs(self, final=False):
        sm = self.summary(final)
        atomic_write(os.path.join(self.out, "summary.json"), json.dumps(sm, indent=1, default=str))
        atomic_write(os.path.join(self.out, "summary.txt"), self.summary_text(sm))
        atomic_write(os.path.join(self.out, "benches.json"), json.dumps(self.bench_reports, indent=1))
        tmp = os.path.join(self.out, ".logs.tar.gz.tmp")
        with tarfile.open(tmp, "w:gz") as tar:
            tar.add(self.logs, arcname="logs")
        os.replace(tmp, os.path.join(self.out, "logs.tar.gz"))


def atomic_write(path, text):
    tmp = path + ".tmp"
    with open(tmp, "w") as f:
        f.write(text)
    os.replace(tmp, path)


def parse_libtest(text):
    """Counts from libtest's result lines (summed, in case of several) and the failed names."""
    res = {"result": None, "passed": 0, "failed": 0, "ignored": 0, "filtered": 0}
    for m in re.finditer(r"^test result: (ok|FAILED)\. (\d+) passed; (\d+) failed; (\d+) ignored; (\d+) measured; "
                         r"(\d+) filtered out", text, re.M):
        res["result"] = m.group(1) if res["result"] in (None, "ok") else res["result"]
        res["passed"] += int(m.group(2))
        res["failed"] += int(m.group(3))
        res["ignored"] += int(m.group(4))
        res["filtered"] += int(m.group(6))
    if res["result"] is None:
        # Cut off or crashed: what finished before.
        res["passed"] = len(re.findall(r"^test \S+ \.\.\. ok$", text, re.M))
        res["failed"] = len(re.findall(r"^test \S+ \.\.\. FAILED$", text, re.M))
        running = set(re.findall(r"^test (\S+) has been running for over", text, re.M))
        if running:
            res["running_when_stopped"] = sorted(running)
    res["failed_tests"] = sorted(set(re.findall(r"^test (\S+) \.\.\. FAILED$", text, re.M)))
    return res


def last_json_object(text):
    start = text.rfind("\n{")
    while start != -1:
        try:
            return json.loads(text[start + 1:])
        except ValueError:
            start = text.rfind("\n{", 0, start)
    try:
        return json.loads(text[text.index("{"):])
    except ValueError:
        return None


def headline(step, reports):
    """A one-line digest of the numbers a step is for (the full tables are in summary.txt)."""
    try:
        if step == "bench:train" and "train" in reports:
            cases = reports["train"].get("cases") or reports["train"].get("results") or []
            return "; ".join(f"{c['case']}: {c['wall_ms_per_iteration']:.1f} ms/it" for c in cases)
    except (KeyError, TypeError, ValueError):
        return None
    return None


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("run")
    r.add_argument("--mode", choices=["device", "local"], required=True)
    r.add_argument("--root", required=True)
    r.add_argument("--payload", required=True)
    r.add_argument("--work", required=True)
    r.add_argument("--out", required=True)
    r.add_argument("--smoke", action="store_true")
    sys.exit(Runner(ap.parse_args()).run())


if __name__ == "__main__":
    main()
