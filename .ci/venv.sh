# Sourced by the CI scripts: `ensure_venv VENV REQUIREMENTS [PIP_FLAGS...]` creates the Python
# venv VENV (with $PYTHON, default python3) if missing and installs the pinned REQUIREMENTS
# into it when they changed since the last install (a stamp file holds their hash).
ensure_venv() {
  local venv=$1 req=$2
  shift 2
  local stamp=$venv/.requirements.sha256 want
  want=$(sha256sum "$req" | cut -d' ' -f1)
  if [ ! -x "$venv/bin/python" ]; then
    echo "== creating the venv $venv"
    "${PYTHON:-python3}" -m venv "$venv"
  fi
  if [ "$(cat "$stamp" 2>/dev/null || true)" != "$want" ]; then
    echo "== pip install -r $req"
    "$venv/bin/python" -m pip install --quiet --disable-pip-version-check "$@" -r "$req"
    echo "$want" >"$stamp"
  fi
}
