"""Static checks of the Kubernetes manifests and the compose files (run by .ci/k8s-validate.sh).

    python k8s_validate.py --versions "1.30 1.37" --k8s-dir deploy/k8s --compose FILE...

* Every YAML document under the manifest folder (and its subfolders) is validated with the
  Kubernetes JSON schemas that kubernetes-validate bundles, in strict mode (a field the schema
  does not know is an error), once per Kubernetes version. A kind without a schema, a duplicate
  key, a `metadata.namespace` (the manifests are applied with `-n`) or two objects of the same
  kind and name are errors too.
* Cross-checks that no schema can make: selectors against the pod labels, Service and probe
  ports against the container's named ports, the HPA's target and its External metrics against
  the prometheus-adapter rules, the PDB against the HPA minimum, and the termination grace
  period against CFM_GRACE plus the preStop sleep.
* Compose files: parsed (duplicate keys are errors), and in the cfm services the stop grace
  period must exceed CFM_GRACE. (Their schema is checked by check-jsonschema in the shell
  script.)

Exit status 1 when anything failed, with one line per problem.
"""

import argparse
import os
import re
import sys

import kubernetes_validate
import yaml
from kubernetes_validate import utils as kv_utils

errors = []


def fail(where, message):
    errors.append(f"{where}: {message}")
    print(f"ERROR {where}: {message}")


class StrictLoader(yaml.SafeLoader):
    """SafeLoader that rejects a key given twice in one mapping (merge keys aside)."""

    def construct_mapping(self, node, deep=False):
        seen = set()
        for key_node, _ in node.value:
            if key_node.tag == "tag:yaml.org,2002:merge":
                continue
            key = self.construct_object(key_node, deep=True)
            if key in seen:
                raise yaml.constructor.ConstructorError(
                    None, None, f"duplicate key {key!r}", key_node.start_mark
                )
            seen.add(key)
        return super().construct_mapping(node, deep=deep)


def load_all(path):
    try:
        with open(path) as fh:
            return [d for d in yaml.load_all(fh, Loader=StrictLoader) if d is not None]
    except yaml.YAMLError as e:
        fail(path, f"YAML: {e}")
        return []


def seconds(text):
    """Compose durations (`45s`, `1m30s`) in seconds."""
    total, unit = 0.0, {"h": 3600, "m": 60, "s": 1, "ms": 0.001}
    for number, u in re.findall(r"(\d+(?:\.\d+)?)(ms|h|m|s)", str(text)):
        total += float(number) * unit[u]
    return total


def matches(selector, labels):
    return all(labels.get(k) == v for k, v in (selector or {}).items())


def validate_schemas(path, docs, versions):
    for doc in docs:
        if not isinstance(doc, dict) or "apiVersion" not in doc or "kind" not in doc:
            fail(path, "a document without apiVersion and kind")
            continue
        what = f"{path} {doc['kind']}/{(doc.get('metadata') or {}).get('name', '?')}"
        if (doc.get("metadata") or {}).get("namespace"):
            fail(what, "metadata.namespace is set; the manifests are namespace-free")
        for version in versions:
            try:
                used = kubernetes_validate.validate(doc, version, strict=True)
            except kubernetes_validate.ValidationError as e:
                where = ".".join(str(p) for p in e.path) or "(top)"
                fail(what, f"Kubernetes {e.version}: {where}: {e.message}")
                continue
            except kv_utils.SchemaNotFoundError as e:
                fail(what, e.message)
                continue
            except kv_utils.VersionNotSupportedError as e:
                fail(what, e.message)
                continue
            if used != kv_utils.major_minor(version):
                fail(what, f"validated against {used} instead of {version}")
            else:
                print(f"ok    {what} (Kubernetes {used}, strict)")


def env_of(container):
    return {e["name"]: e.get("value") for e in container.get("env", []) if "name" in e}


def cross_check(objs, adapter_rules):
    by_kind = {}
    for path, doc in objs:
        key = (doc["kind"], doc["metadata"]["name"])
        if key in by_kind:
            fail(path, f"{key[0]}/{key[1]} is defined twice")
        by_kind[key] = (path, doc)
    deployments = {n: d for (k, n), (_, d) in by_kind.items() if k == "Deployment"}
    for (kind, name), (path, doc) in by_kind.items():
        what = f"{path} {kind}/{name}"
        spec = doc.get("spec", {})
        if kind == "Deployment":
            labels = spec["template"]["metadata"].get("labels", {})
            if not matches(spec["selector"].get("matchLabels"), labels):
                fail(what, "spec.selector does not match the pod template's labels")
            pod = spec["template"]["spec"]
            for c in pod["containers"]:
                ports = {p.get("name") for p in c.get("ports", [])}
                for probe in ("startupProbe", "livenessProbe", "readinessProbe"):
                    port = (c.get(probe) or {}).get("httpGet", {}).get("port")
                    if isinstance(port, str) and port not in ports:
                        fail(what, f"{c['name']}.{probe} names port {port!r}, not a container port")
                env = env_of(c)
                grace = float(env.get("CFM_GRACE") or 30)
                pre = (c.get("lifecycle") or {}).get("preStop") or {}
                sleep = (pre.get("sleep") or {}).get("seconds") or 0
                cmd = (pre.get("exec") or {}).get("command") or []
                if len(cmd) == 2 and cmd[0].endswith("sleep"):
                    sleep = float(cmd[1])
                tgps = pod.get("terminationGracePeriodSeconds", 30)
                if not tgps > grace + sleep:
                    fail(what, f"terminationGracePeriodSeconds {tgps} is not above CFM_GRACE "
                               f"{grace:g} + preStop {sleep:g}")
        elif kind == "Service":
            targets = [d for d in deployments.values()
                       if matches(spec.get("selector"), d["spec"]["template"]["metadata"]["labels"])]
            if not targets:
                fail(what, "its selector matches no Deployment's pods")
            for d in targets:
                names = {p.get("name") for c in d["spec"]["template"]["spec"]["containers"]
                         for p in c.get("ports", [])}
                for p in spec.get("ports", []):
                    t = p.get("targetPort")
                    if isinstance(t, str) and t not in names:
                        fail(what, f"targetPort {t!r} is not a named container port")
        elif kind == "HorizontalPodAutoscaler":
            ref = spec["scaleTargetRef"]
            target = deployments.get(ref["name"]) if ref["kind"] == "Deployment" else None
            if target is None:
                fail(what, f"scaleTargetRef {ref['kind']}/{ref['name']} is not defined here")
            elif target["spec"].get("replicas", 1) < spec.get("minReplicas", 1):
                fail(what, "the Deployment's replicas are below minReplicas")
            if spec.get("minReplicas", 1) > spec["maxReplicas"]:
                fail(what, "minReplicas is above maxReplicas")
            for m in spec.get("metrics", []):
                if m["type"] == "External":
                    metric = m["external"]["metric"]["name"]
                    if metric not in adapter_rules:
                        fail(what, f"External metric {metric!r} has no prometheus-adapter "
                                   f"externalRule (found: {sorted(adapter_rules) or 'none'})")
        elif kind == "PodDisruptionBudget":
            sel = spec.get("selector", {}).get("matchLabels")
            if not any(matches(sel, d["spec"]["template"]["metadata"]["labels"])
                       for d in deployments.values()):
                fail(what, "its selector matches no Deployment's pods")
            hpas = [d for (k, _), (_, d) in by_kind.items() if k == "HorizontalPodAutoscaler"]
            floor = min([h["spec"].get("minReplicas", 1) for h in hpas] or
                        [d["spec"].get("replicas", 1) for d in deployments.values()] or [1])
            ma = spec.get("minAvailable")
            if isinstance(ma, int) and ma >= floor:
                fail(what, f"minAvailable {ma} leaves no pod to evict at {floor} replicas")


def adapter_rules_of(objs):
    """External metric names served by prometheus-adapter configurations (ConfigMaps)."""
    names = set()
    for path, doc in objs:
        if doc["kind"] != "ConfigMap" or "config.yaml" not in (doc.get("data") or {}):
            continue
        try:
            conf = yaml.load(doc["data"]["config.yaml"], Loader=StrictLoader) or {}
        except yaml.YAMLError as e:
            fail(path, f"config.yaml: {e}")
            continue
        for rule in conf.get("externalRules", []):
            for field in ("seriesQuery", "metricsQuery", "name"):
                if field not in rule:
                    fail(path, f"an externalRule without {field}")
            if "<<.Series>>" not in rule.get("metricsQuery", ""):
                fail(path, "an externalRule whose metricsQuery lacks <<.Series>>")
            name = rule.get("name", {})
            if "as" in name:
                names.add(name["as"])
            elif "matches" in name:
                names.add(name["matches"].strip("^$"))
    return names


def check_compose(path):
    docs = load_all(path)
    if len(docs) != 1 or not isinstance(docs[0], dict) or "services" not in docs[0]:
        if docs:
            fail(path, "not a compose file (one mapping with `services`)")
        return
    before = len(errors)
    for name, svc in docs[0]["services"].items():
        env = svc.get("environment") or {}
        if isinstance(env, list):
            env = dict(e.split("=", 1) for e in env if "=" in e)
        if "CFM_GRACE" in env or svc.get("image", "").startswith("cfm:"):
            grace = float(env.get("CFM_GRACE", 30))
            stop = seconds(svc.get("stop_grace_period", "10s"))
            if not stop > grace:
                fail(f"{path} {name}", f"stop_grace_period {stop:g} s is not above CFM_GRACE {grace:g} s")
    if len(errors) == before:
        print(f"ok    {path} (YAML, {len(docs[0]['services'])} services)")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--versions", required=True)
    ap.add_argument("--k8s-dir", required=True)
    ap.add_argument("--compose", nargs="*", default=[])
    a = ap.parse_args()
    versions = a.versions.split()

    files = sorted(
        os.path.join(root, f)
        for root, _, names in os.walk(a.k8s_dir)
        for f in names
        if f.endswith((".yaml", ".yml"))
    )
    if not files:
        fail(a.k8s_dir, "no manifests found")
    objs, app = [], []
    for path in files:
        docs = load_all(path)
        validate_schemas(path, docs, versions)
        good = [d for d in docs if isinstance(d, dict) and "kind" in d and "metadata" in d]
        objs += [(path, d) for d in good]
        # The manifests applied with the service are the top-level ones; subfolders hold
        # configuration for other components (the prometheus-adapter rule).
        if os.path.dirname(path) == os.path.normpath(a.k8s_dir):
            app += [(path, d) for d in good]
    try:
        cross_check(app, adapter_rules_of(objs))
    except (KeyError, TypeError, AttributeError) as e:
        fail(a.k8s_dir, f"cross-checks could not read a field: {e!r}")
    for path in a.compose:
        check_compose(path)

    print(f"{len(files)} manifest files, {len(objs)} objects, Kubernetes {', '.join(versions)}: "
          f"{len(errors)} error(s)")
    return 1 if errors else 0


if __name__ == "__main__":
    sys.exit(main())
