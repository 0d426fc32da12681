#!/usr/bin/env bash
# The whole test suite on a fresh machine that has the Rust toolchain, Python 3 and
# Node.js: builds every release binary and tool (the tests then find every crate they
# share with them already built: aligned-features), the Python environment the
# integration tests start (inside the first test it would count against its time bound),
# then runs the suite, each test its own process, as many at once as there are cores (a
# test whose stack runs on the realtime clock takes the machine alone: tests/src/machine.rs).
# With cargo-nextest the arguments go to `cargo nextest run`; without it the suite runs
# under tests/run_suite.py over the same test binaries, and the arguments are test-name
# substrings.
set -euo pipefail
cd "$(dirname "$0")"
echo "test.sh: building the release binaries and the tests (the first time on a fresh 2-core machine: a few minutes)" >&2
cargo build --release --workspace --bins
echo "test.sh: the release binaries built (${SECONDS} s so far)" >&2
if [ ! -f target/py-venv/.ready ]; then
  echo "test.sh: making the Python environment target/py-venv (iceoryx2, mcap)" >&2
  python3 -m venv target/py-venv
  target/py-venv/bin/python -m pip install -q -r examples/python/requirements.txt
  touch target/py-venv/.ready
fi
if command -v cargo-nextest >/dev/null 2>&1; then
  exec cargo nextest run --workspace --release "$@"
fi
echo "test.sh: cargo-nextest is not installed: the suite runs under tests/run_suite.py, one process a test as nextest does (\`cargo install cargo-nextest --locked\` for nextest's own runner and its -E filters; the arguments are then test-name substrings)" >&2
# The test binaries of the same selection as the build above and nextest's (--workspace),
# so nothing is built with other features; cargo lists them in its JSON messages.
cargo test --workspace --release --no-run --message-format=json-render-diagnostics >target/test-binaries.json
echo "test.sh: the test binaries built (${SECONDS} s so far)" >&2
exec python3 tests/run_suite.py target/test-binaries.json "$@"
