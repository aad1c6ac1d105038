#!/usr/bin/env bash
# The two-mesh flow against a running cfm service, with curl only.
#   docker/client.sh [BASE_URL] SOURCE_MESH TARGET_MESH
# Uploads both meshes (POST /meshes), matches them by id (POST /match), prints the answer's
# summary and writes the full correspondence JSON to match.json.
set -euo pipefail
base=${1:-http://127.0.0.1:8080}
src=${2:?source mesh file}
tgt=${3:?target mesh file}

upload() {
  # The format is sniffed from the content; Content-Type could name it (model/obj, ...).
  curl -sS --fail-with-body -X POST --data-binary "@$1" \
    -H 'Content-Type: application/octet-stream' "$base/meshes"
}
id_of() { sed -n 's/.*"id"[[:space:]]*:[[:space:]]*"\([0-9a-f]*\)".*/\1/p'; }

curl -sS --fail "$base/healthz" >/dev/null
sid=$(upload "$src" | id_of)
tid=$(upload "$tgt" | id_of)
echo "source id $sid"
echo "target id $tid"
curl -sS --fail-with-body -X POST -H 'Content-Type: application/json' \
  -d "{\"source\":\"$sid\",\"target\":\"$tid\"}" "$base/match" -o match.json
python3 - match.json <<'PY' 2>/dev/null || head -c 400 match.json
import json, sys
m = json.load(open(sys.argv[1]))
print("target_to_source:", len(m["target_to_source"]), "entries")
print("source_to_target:", len(m["source_to_target"]), "entries")
print("seconds:", m.get("seconds"))
PY
echo "full answer in match.json"
# The same in one request, without storing the meshes:
#   curl -F source=@"$src" -F target=@"$tgt" "$base/match"
