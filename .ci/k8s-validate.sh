#!/usr/bin/env bash
# Static checks of the deployment files; no cluster and no Docker engine needed.
#
#   .ci/k8s-validate.sh [K8S_DIR [COMPOSE_FILE...]]
#   (defaults: deploy/k8s, docker/compose.yaml and docker/compose.cluster.yaml)
#
# * A Python venv (CFM_K8S_VENV, default target/k8s-venv, inside the git-ignored target folder)
#   gets the pinned .ci/k8s-requirements.txt on first use; PyPI is the only network access, and
#   later runs reuse it (a stamp file holds the requirements' hash).
# * Kubernetes: every document of K8S_DIR/**/*.yaml against the JSON schemas bundled in
#   kubernetes-validate, strict (unknown fields are errors), for each Kubernetes version in
#   CFM_K8S_VERSIONS (default "1.30 1.37": the oldest version these manifests are meant for and
#   the newest the package knows), plus cross-checks between the objects (.ci/k8s_validate.py).
# * Compose: each file against the compose-spec schema (check-jsonschema's bundled copy), a YAML
#   parse with duplicate keys refused, stop_grace_period above CFM_GRACE; then
#   `docker compose config -q` where the Compose plugin is installed (skipped otherwise), and
#   `nginx -t` of the nginx configuration given inline in a compose file where nginx is
#   installed (skipped otherwise).
#
# Exit status non-zero on any error.
set -euo pipefail
cd "$(dirname "$0")/.."
t_start=$(date +%s)
k8s_dir=${1:-deploy/k8s}
if [ $# -gt 1 ]; then
  compose=("${@:2}")
else
  compose=(docker/compose.yaml docker/compose.cluster.yaml)
fi
versions=${CFM_K8S_VERSIONS:-1.30 1.37}
venv=${CFM_K8S_VENV:-target/k8s-venv}

# ---- venv
source .ci/venv.sh
ensure_venv "$venv" .ci/k8s-requirements.txt --only-binary=:all:
"$venv/bin/python" -c 'import importlib.metadata as m
print("==", ", ".join(f"{p} {m.version(p)}" for p in ("kubernetes-validate", "check-jsonschema")))'

status=0

# ---- Kubernetes manifests and the compose files' YAML
echo "== manifests in $k8s_dir against Kubernetes $versions (strict), and cross-checks"
"$venv/bin/python" .ci/k8s_validate.py --versions "$versions" --k8s-dir "$k8s_dir" \
  --compose "${compose[@]}" || status=1

# ---- compose files against the compose-spec schema
echo "== compose files against the compose-spec schema"
"$venv/bin/check-jsonschema" --builtin-schema vendor.compose-spec "${compose[@]}" || status=1

if docker compose version >/dev/null 2>&1; then
  for f in "${compose[@]}"; do
    echo "== docker compose -f $f config -q"
    docker compose -f "$f" config -q || status=1
  done
else
  echo "== docker compose config: skipped (no Docker Compose plugin on this machine)"
fi

# ---- the inline nginx configuration
if command -v nginx >/dev/null 2>&1; then
  work=$(mktemp -d)
  trap 'rm -rf "$work"' EXIT
  # Compose's `$$` is nginx's `$`; the upstream host names only resolve inside the compose
  # network, so they become 127.0.0.1 for the test.
  "$venv/bin/python" - "$work" "${compose[@]}" <<'EOF' || status=1
import os, re, sys, yaml
work, files = sys.argv[1], sys.argv[2:]
n = 0
for path in files:
    d = yaml.safe_load(open(path)) or {}
    configs = d.get("configs") or {}
    for svc in (d.get("services") or {}).values():
        for c in svc.get("configs") or []:
            if not isinstance(c, dict) or not str(c.get("target", "")).endswith("nginx.conf"):
                continue
            text = (configs.get(c["source"]) or {}).get("content")
            if text is None:
                continue
            text = text.replace("$$", "$")
            text = re.sub(r"(\bserver\s+)[A-Za-z0-9_.-]+:(\d+)", r"\g<1>127.0.0.1:\2", text)
            n += 1
            out = os.path.join(work, f"nginx-{n}.conf")
            open(out, "w").write(text)
            open(out + ".from", "w").write(f"{path}, configs.{c['source']}")
EOF
  for conf in "$work"/nginx-*.conf; do
    [ -e "$conf" ] || continue
    echo "== nginx -t: $(cat "$conf.from")"
    nginx -t -q -p "$work" -c "$conf" 2>&1 || status=1
  done
else
  echo "== nginx -t: skipped (nginx is not installed; apt-get install nginx to check the inline configuration)"
fi

echo "== k8s-validate: $([ "$status" -eq 0 ] && echo ok || echo FAILED) after $(($(date +%s) - t_start)) s"
exit "$status"
