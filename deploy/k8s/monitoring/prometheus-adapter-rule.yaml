# The prometheus-adapter rule behind the HPA's External metric `cfm_jobs_queued`
# (../cfm-hpa.yaml). Not applied with the service: it belongs in the adapter's namespace.
#
# With the prometheus-community/prometheus-adapter Helm chart, either
#   kubectl apply -n monitoring -f deploy/k8s/monitoring/prometheus-adapter-rule.yaml
#   helm upgrade --install prometheus-adapter prometheus-community/prometheus-adapter \
#     -n monitoring --set rules.existing=cfm-prometheus-adapter ...
# (`rules.existing` replaces all of the chart's rules: merge in any the cluster already uses),
# or copy the `externalRules` entry below into the chart's `rules.external` values.
#
# Every cfm replica reports the depth of the same shared stream (cfm-work), so the query takes
# the max over the pods of a namespace; a sum would count the queue once per pod.
apiVersion: v1
kind: ConfigMap
metadata:
  name: cfm-prometheus-adapter
  labels:
    app.kubernetes.io/name: cfm
    app.kubernetes.io/component: autoscaling
data:
  config.yaml: |
    externalRules:
      - seriesQuery: 'cfm_jobs_queued{namespace!=""}'
        resources:
          overrides:
            namespace:
              resource: namespace
        name:
          matches: "^cfm_jobs_queued$"
          as: "cfm_jobs_queued"
        metricsQuery: 'max(<<.Series>>{<<.LabelMatchers>>}) by (namespace)'
