#!/usr/bin/env bash
# The Python module's tests: `pip install ./python` into a venv under target/ (maturin and
# the module built from source by pip), pyFM and pytest beside it, then pytest against the
# release `cfm` binary (CFM_BIN, default target/release/cfm).
set -euo pipefail
cd "$(dirname "$0")/.."
source .ci/venv.sh
venv=${CFM_PY_VENV:-target/py-venv}
ensure_venv "$venv" python/test-requirements.txt
echo "== the module's Rust code: fmt, clippy"
cargo fmt --manifest-path python/Cargo.toml -- --check
cargo clippy --locked --manifest-path python/Cargo.toml --release -- -D warnings
echo "== pip install ./python"
"$venv/bin/python" -m pip install --quiet --disable-pip-version-check ./python
export CFM_BIN=${CFM_BIN:-$(pwd)/target/release/cfm}
echo "== pytest python/tests (CFM_BIN=$CFM_BIN)"
"$venv/bin/python" -m pytest -q python/tests
