"""Schemathesis hooks of .ci/schemathesis.sh: steer generated requests to real meshes.

Loaded through SCHEMATHESIS_HOOKS=schemathesis_hooks (with .ci on PYTHONPATH). Without help,
almost every generated mesh id is unknown and every request ends in a 404 before the compute
paths. A `before_call` hook therefore edits each case just before it is sent; schemathesis
revalidates the case afterwards, and the edits of negative cases keep types, so a negative
case stays negative unless its only fault was edited away (then it is checked as a positive
one):

* in every case, a mesh-id field (`mesh`, `source`, `target` of JSON bodies; the `id` path
  parameters of `/meshes/{id}` and `/meshes/{id}/geometry`) that is a string but not already a 64-hex id gets a real id 4 times out of 5
  (the stateful phase's ids taken from earlier answers are kept, so `use_after_free` stays
  meaningful); `DELETE /meshes/{id}` gets a dedicated expendable mesh, re-uploaded before
  such a call, instead of a generated id or of one of the stored meshes (which a stateful
  link GET -> DELETE could otherwise delete under the other operations);
* in positive (schema-valid) cases only, the limits that are the server's configuration and
  not the contract's are respected: basis sizes above the server's --max-k, descriptor
  counts above 200 and iterations above 300 are folded back into range, absent basis sizes
  get a small value 7 times out of 10, landmark vertices are taken modulo 500 (the smallest
  stored mesh has 512 vertices), a `/pointmap` map gets consistent rows, cols and data
  (k×k, k ≤ 16; the generated `order` and `direction` are kept), multipart `/match` gets
  real mesh files, and `POST /meshes` gets a small valid mesh in the format the request
  names (its `format` query, else a model/* Content-Type, else OFF): the contract cannot say
  what a valid mesh file is, and random bytes would only ever be answered 422;
* a positive `POST /evaluate` gets a map into the first 500 source vertices and a truth
  file of up to 20 rows that fits it;
* a positive `POST /jobs` body is made consistent with its kind (the fields of one form:
  a spectrum, one pair, a source against targets, every pair of a list; real mesh ids; sizes
  folded as above), which the flat schema of the route cannot say; the `id` of
  `/jobs/{id}` and `/results/{id}` is the id of a job accepted earlier 7 times out of 10;
* an `after_call` hook records the ids of accepted jobs and appends one JSON line per request
  (operation, generation mode, status) to $CFM_ST_CALLS, which .ci/schemathesis.sh
  summarises (are the compute paths reached?).

The mesh media types (model/off, model/obj, model/ply) are sent as the text or bytes of the
body. Substituted files are given as text (str), not bytes: schemathesis counts a bytes body
as schema-violating when it revalidates an edited case. (A contract that describes the
multipart file parts as integer arrays makes the substituted multipart cases schema-violating
all the same; a `type: string` part fixes that.) Choices are drawn from a generator seeded by
the case itself, so a case replays identically.

Environment (set by .ci/schemathesis.sh):
  CFM_ST_IDS        comma-separated ids of the uploaded meshes
  CFM_ST_FILES      comma-separated paths of their files (same order)
  CFM_ST_SPARE      path of the expendable mesh's OFF file (for DELETE)
  CFM_ST_BASE       the server's base URL (for re-uploading the expendable mesh)
  CFM_ST_MAX_K      the server's --max-k
  CFM_ST_CALLS      where to append the per-request lines (optional)
  CFM_API_KEY       optional; sent as `Authorization: Bearer KEY` on the re-uploads
"""

import hashlib
import json
import os
import random
import re
import urllib.request

import schemathesis

IDS = [x for x in os.environ.get("CFM_ST_IDS", "").split(",") if x]
FILES = [x for x in os.environ.get("CFM_ST_FILES", "").split(",") if x]
SPARE = os.environ.get("CFM_ST_SPARE")
BASE = os.environ.get("CFM_ST_BASE", "")
MAX_K = int(os.environ.get("CFM_ST_MAX_K", "60"))
API_KEY = os.environ.get("CFM_API_KEY")
CALLS = os.environ.get("CFM_ST_CALLS")
HEX64 = re.compile(r"^[0-9a-f]{64}$")
ID_FORM = re.compile(r"^[0-9a-fA-F]{64}$")  # the contract's pattern of a mesh id
_file_cache = {}



@schemathesis.serializer("model/off", "model/obj", "model/ply")
def _mesh_serializer(ctx, value):
    """The mesh media types of POST /meshes carry the file as it is."""
    if isinstance(value, bytes):
        return value
    if isinstance(value, str):
        return value.encode()
    return json.dumps(value, default=repr).encode()
_spare_id = None


def _text(path):
    if path not in _file_cache:
        with open(path) as f:
            _file_cache[path] = f.read()
    return _file_cache[path]


def _rng(case):
    seed = json.dumps([case.operation.label, case.path_parameters, case.query, _plain(case.body)],
                      sort_keys=True, default=repr)
    return random.Random(hashlib.sha256(seed.encode()).digest())


def _plain(body):
    if isinstance(body, (bytes, bytearray)):
        return hashlib.sha256(bytes(body)).hexdigest()
    return body


def _upload(data):
    req = urllib.request.Request(BASE + "/meshes", data=data, method="POST",
                                 headers={"Content-Type": "model/off"})
    if API_KEY:
        req.add_header("Authorization", f"Bearer {API_KEY}")
    try:
        with urllib.request.urlopen(req, timeout=30) as r:
            return json.loads(r.read())["id"]
    except Exception:
        return None


def _small_mesh(rng, fmt):
    """An octahedron with jittered vertices, as OFF, OBJ or ASCII PLY text."""
    pts = [(1, 0, 0), (-1, 0, 0), (0, 1, 0), (0, -1, 0), (0, 0, 1), (0, 0, -1)]
    pts = [tuple(c * rng.uniform(0.5, 2.0) for c in p) for p in pts]
    faces = [(0, 2, 4), (2, 1, 4), (1, 3, 4), (3, 0, 4), (2, 0, 5), (1, 2, 5), (3, 1, 5), (0, 3, 5)]
    xyz = [" ".join(f"{c:.6f}" for c in p) for p in pts]
    if fmt == "obj":
        lines = [f"v {p}" for p in xyz] + [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in faces]
    elif fmt == "ply":
        lines = ["ply", "format ascii 1.0", "element vertex 6", "property float x",
                 "property float y", "property float z", "element face 8",
                 "property list uchar int vertex_indices", "end_header"]
        lines += xyz + [f"3 {a} {b} {c}" for a, b, c in faces]
    else:
        lines = ["OFF", "6 8 0"] + xyz + [f"3 {a} {b} {c}" for a, b, c in faces]
    return "\n".join(lines) + "\n"


def _id_field(rng, value, positive):
    """A stored mesh's id instead of a generated one, 8 times out of 10. In a negative case only
    an id of the contract's form is replaced: an id that breaks the form may be the case's one
    violation, and repairing it would turn the case into a schema-valid one that the other
    repairs (sizes, landmarks) have not made acceptable."""
    if not isinstance(value, str) or HEX64.match(value) or not IDS:
        return value
    if not positive and not ID_FORM.match(value):
        return value
    return rng.choice(IDS) if rng.random() < 0.8 else value


def _int(v):
    """An integer as JSON Schema counts them (integral floats such as 840.0 included)."""
    if isinstance(v, float):
        return v.is_integer()
    return isinstance(v, int) and not isinstance(v, bool)


def _fold(obj, key, cap, low=0):
    if isinstance(obj, dict) and _int(obj.get(key)) and obj[key] > cap:
        obj[key] = low + int(obj[key]) % (cap + 1 - low)


def _sizes(rng, obj, keys):
    """Positive cases: basis sizes within --max-k, and small ones 7 times out of 10."""
    if not isinstance(obj, dict):
        return
    small = rng.random() < 0.7
    for key in keys:
        _fold(obj, key, MAX_K, 1)
        if small and obj.get(key) is None:
            obj[key] = rng.randint(2, 24)
    k, k_init = obj.get("k"), obj.get("k_init")
    if _int(k) and _int(k_init) and k_init > k:  # the contract cannot say k_init <= k
        obj["k"], obj["k_init"] = k_init, k


def _landmarks(obj):
    marks = obj.get("landmarks") if isinstance(obj, dict) else None
    if isinstance(marks, list):
        obj["landmarks"] = [[int(v) % 500 if _int(v) else v for v in pair] if isinstance(pair, list) else pair
                            for pair in marks]


def _descriptors(obj):
    d = obj.get("descriptors") if isinstance(obj, dict) else None
    if isinstance(d, dict):
        _fold(d, "count", 200)
        _landmarks(d)


def _positive(case):
    meta = case.meta
    return meta is None or not meta.generation.mode.is_negative


def _upload_format(case):
    fmt = (case.query or {}).get("format") if isinstance(case.query, dict) else None
    if isinstance(fmt, str) and fmt.lower() in ("off", "obj", "ply"):
        return fmt.lower()
    mt = (case.media_type or "").lower()
    for f in ("obj", "ply"):
        if mt == f"model/{f}":
            return f
    return "off"


def _job_body(rng, body):
    """A positive `POST /jobs` body made consistent with its kind: the fields of one form
    (a spectrum; one pair; a source against targets; every pair of a list), real mesh ids,
    basis sizes within --max-k, landmarks only for one pair."""
    if body.get("kind") == "spectrum":
        for key in ("source", "target", "targets", "meshes", "options"):
            body.pop(key, None)
        body["mesh"] = rng.choice(IDS)
        _sizes(rng, body, ("k",))
        return
    for key in ("mesh", "k", "eigenvectors", "source", "target", "targets", "meshes"):
        body.pop(key, None)
    form = rng.choice(("pair", "targets", "meshes"))
    if form == "pair":
        body["source"], body["target"] = rng.choice(IDS), rng.choice(IDS)
    elif form == "targets":
        body["source"] = rng.choice(IDS)
        body["targets"] = [rng.choice(IDS) for _ in range(rng.randint(1, 3))]
    else:
        body["meshes"] = rng.sample(IDS, min(len(IDS), rng.randint(2, 3)))
    opts = body.get("options")
    if isinstance(opts, dict):
        _sizes(rng, opts, ("k", "k_init"))
        if form == "pair":
            _landmarks(opts)
        else:
            opts.pop("landmarks", None)


_job_ids = []


def _evaluation(rng, body):
    """A map into the first 500 source vertices (every stored mesh has at least 512) and a
    truth file of up to 20 rows that fits it."""
    t2s = body["target_to_source"] = [int(x) % 500 for x in body["target_to_source"]] or [0]
    rows = [f"{rng.randrange(len(t2s))} {rng.randrange(500)}" for _ in range(rng.randint(1, 20))]
    body["truth"] = "\n".join(rows) + "\n"


@schemathesis.hook
def before_call(ctx, case, kwargs):
    global _spare_id
    op = case.operation
    method, path = op.method.upper(), op.path
    rng = _rng(case)
    positive = _positive(case)
    if path in ("/jobs/{id}", "/results/{id}") and isinstance(case.path_parameters, dict):
        # the id of a job submitted earlier in the run, most of the time
        if _job_ids and rng.random() < 0.7:
            case.path_parameters["id"] = rng.choice(_job_ids)
        return
    if path == "/meshes/{id}/geometry" and isinstance(case.path_parameters, dict):
        case.path_parameters["id"] = _id_field(rng, case.path_parameters.get("id"), positive)
        return
    if path == "/meshes/{id}" and isinstance(case.path_parameters, dict):
        pid = case.path_parameters.get("id")
        if method == "DELETE" and SPARE and isinstance(pid, str):
            # a stored mesh's id can reach DELETE through a stateful link (GET -> DELETE)
            if pid in IDS or (not HEX64.match(pid) and rng.random() < 0.8):
                _spare_id = _upload(_text(SPARE).encode()) or _spare_id
                if _spare_id:
                    case.path_parameters["id"] = _spare_id
        else:
            case.path_parameters["id"] = _id_field(rng, pid, positive)
        return
    if path == "/meshes" and method == "POST":
        if positive:
            case.body = _small_mesh(rng, _upload_format(case))
        return
    body = case.body
    if not isinstance(body, dict):
        return
    if path == "/match" and (case.media_type or "").startswith("multipart/"):
        if positive and FILES:
            body["source"], body["target"] = _text(rng.choice(FILES)), _text(rng.choice(FILES))
            opts = body.get("options")
            if isinstance(opts, dict):
                _sizes(rng, opts, ("k", "k_init"))
                _landmarks(opts)
        return
    for key in ("mesh", "source", "target"):
        if key in body:
            body[key] = _id_field(rng, body[key], positive)
    if not positive:
        return
    if path == "/match":
        opts = body.get("options")
        if opts is None and rng.random() < 0.7:
            opts = body["options"] = {}
        if isinstance(opts, dict):
            _sizes(rng, opts, ("k", "k_init"))
            _landmarks(opts)
    elif path in ("/spectrum", "/fmap", "/cfm"):
        _sizes(rng, body, ("k",))
        _fold(body, "iterations", 300, 1)
        _descriptors(body)
    elif path == "/jobs" and IDS:
        _job_body(rng, body)
    elif path == "/evaluate" and isinstance(body.get("target_to_source"), list):
        _evaluation(rng, body)
    elif path == "/pointmap" and isinstance(body.get("map"), dict):
        k = rng.randint(2, 16)
        body["map"].update(rows=k, cols=k, data=[rng.uniform(-1, 1) for _ in range(k * k)])


@schemathesis.hook
def after_call(ctx, case, response):
    if case.operation.path == "/jobs" and response.status_code == 202:
        try:
            _job_ids.append(response.json()["id"])
        except (ValueError, KeyError, TypeError):
            pass
    if not CALLS:
        return
    meta = case.meta
    line = {"op": f"{case.operation.method.upper()} {case.operation.path}",
            "mode": meta.generation.mode.value if meta else None,
            "phase": meta.phase.name.value if meta and hasattr(meta.phase.name, "value") else None,
            "status": response.status_code}
    with open(CALLS, "a") as f:
        f.write(json.dumps(line) + "\n")
