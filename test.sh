#!/usr/bin/env bash
# The whole test suite on a fresh machine that has the Rust toolchain and Python 3:
# installs cargo-nextest when it is missing, builds every release binary and the Python
# environment the integration tests start (inside the first test they would count
# against its time bound), then runs the suite. Arguments go to `cargo nextest run`.
set -euo pipefail
cd "$(dirname "$0")"
if ! command -v cargo-nextest >/dev/null 2>&1; then
  echo "test.sh: installing cargo-nextest (once, a few minutes)" >&2
  cargo install cargo-nextest --locked
fi
echo "test.sh: building the release binaries (the first time on a fresh 2-core machine: about 13 minutes, then about 6 for the tests)" >&2
cargo build --release --workspace --bins
if [ ! -f target/py-venv/.ready ]; then
  echo "test.sh: making the Python environment target/py-venv (iceoryx2, mcap)" >&2
  python3 -m venv target/py-venv
  target/py-venv/bin/python -m pip install -q -r examples/python/requirements.txt
  touch target/py-venv/.ready
fi
exec cargo nextest run --workspace --release "$@"
