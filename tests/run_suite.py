#!/usr/bin/env python3
"""The suite's runner when cargo-nextest is not installed: what ./test.sh uses then.

It runs every test of the test binaries that `cargo test --workspace --release --no-run
--message-format=json` built (the same selection, so the same features, as the release
build and nextest), one process per test as nextest does, as many at once as the machine
has cores, each in its package's directory as cargo test would. A process per test is
what the machine lock (tests/src/machine.rs) needs: each test claims the machine for
itself, shared or (a realtime stack) alone. Usage:

    run_suite.py CARGO_JSON [SUBSTRING...]

runs the tests whose names contain one of the substrings (all without any), each with a
bound (ARM_TEST_TIMEOUT_S, 240 s: nextest's slow-timeout here), prints one line a test
and the output of each that failed, and exits 1 when one failed.
"""

import concurrent.futures
import json
import os
import signal
import subprocess
import sys
import time
import uuid


def test_binaries(cargo_json):
    """(executable, package directory, label) of each test binary cargo built."""
    found = []
    with open(cargo_json) as f:
        for line in f:
            try:
                msg = json.loads(line)
            except ValueError:
                continue
            if msg.get("reason") == "compiler-artifact" and msg.get("executable") and msg["profile"]["test"]:
                package = os.path.dirname(msg["manifest_path"])
                label = f"{os.path.basename(package)}::{msg['target']['name']}"
                found.append((msg["executable"], package, label))
    return found


def listed(binary, cwd):
    """The tests of a binary that run by default (not the #[ignore]d ones, as nextest)."""

    def names(*only):
        out = subprocess.run(
            [binary, "--list", "--format", "terse", *only], capture_output=True, text=True, check=True, cwd=cwd
        )
        return [line[: -len(": test")] for line in out.stdout.splitlines() if line.endswith(": test")]

    ignored = set(names("--ignored"))
    return [n for n in names() if n not in ignored]


def run_one(binary, cwd, name, env, bound):
    started = time.monotonic()
    child = subprocess.Popen(
        [binary, "--exact", name, "--nocapture"],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        env=env,
        cwd=cwd,
        start_new_session=True,
    )
    try:
        output, _ = child.communicate(timeout=bound)
        code = child.returncode
    except subprocess.TimeoutExpired:
        os.killpg(child.pid, signal.SIGKILL)
        output, _ = child.communicate()
        output += f"\n(killed: still running after {bound} s)\n".encode()
        code = None
    return name, code, time.monotonic() - started, output.decode(errors="replace")


def main():
    if len(sys.argv) < 2:
        sys.exit(__doc__)
    cargo_json, wanted = sys.argv[1], sys.argv[2:]
    tests = [
        (binary, cwd, f"{label} {name}", name)
        for binary, cwd, label in test_binaries(cargo_json)
        for name in listed(binary, cwd)
        if not wanted or any(w in name for w in wanted)
    ]
    bound = float(os.environ.get("ARM_TEST_TIMEOUT_S", "240"))
    # One build check for the whole run (the harness skips cargo's no-op check after it).
    env = dict(os.environ, ARM_TESTS_RUN_ID=uuid.uuid4().hex)
    failed = []
    start = time.monotonic()
    with concurrent.futures.ThreadPoolExecutor(max_workers=os.cpu_count() or 1) as pool:
        futures = {pool.submit(run_one, binary, cwd, n, env, bound): label for binary, cwd, label, n in tests}
        for done, future in enumerate(concurrent.futures.as_completed(futures), 1):
            _, code, took, output = future.result()
            name = futures[future]
            verdict = "PASS" if code == 0 else "FAIL"
            print(f"{verdict} [{took:7.1f}s] ({done}/{len(tests)}) {name}", flush=True)
            if code != 0:
                failed.append(name)
                print(output, flush=True)
    print(f"{len(tests) - len(failed)} of {len(tests)} passed in {time.monotonic() - start:.0f} s", flush=True)
    for name in failed:
        print(f"FAILED {name}")
    sys.exit(1 if failed else 0)


if __name__ == "__main__":
    main()
