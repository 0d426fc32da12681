#!/usr/bin/env bash
# The whole test suite on a fresh machine that has the Rust toolchain, Python 3 and
# Node.js: builds every release binary (the tests then find every crate they share with
# them already built: aligned-features), the Python environment the integration tests start
# (inside the first test it would count against its time bound), then runs the suite.
# With cargo-nextest (the suite's runner: each test its own process, the end-to-end
# stacks one at a time) the arguments go to `cargo nextest run`; without it the suite
# runs under `cargo test` (the end-to-end stacks one at a time there too), and the
# arguments are a test-name filter.
set -euo pipefail
cd "$(dirname "$0")"
echo "test.sh: building the release binaries and the tests (the first time on a fresh 2-core machine: about 15 minutes)" >&2
cargo build --release --workspace --bins
if [ ! -f target/py-venv/.ready ]; then
  echo "test.sh: making the Python environment target/py-venv (iceoryx2, mcap)" >&2
  python3 -m venv target/py-venv
  target/py-venv/bin/python -m pip install -q -r examples/python/requirements.txt
  touch target/py-venv/.ready
fi
if command -v cargo-nextest >/dev/null 2>&1; then
  exec cargo nextest run --workspace --release "$@"
fi
echo "test.sh: cargo-nextest is not installed: the suite runs under cargo test (\`cargo install cargo-nextest --locked\` for nextest's runner and its -E filters)" >&2
cargo test --workspace --release --exclude tests -- "$@"
exec cargo test -p tests --release -- --test-threads=1 "$@"
