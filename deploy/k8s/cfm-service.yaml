# The API: cfm.NAMESPACE.svc:80 → the pods' port 8080 (ready pods only).
apiVersion: v1
kind: Service
metadata:
  name: cfm
  labels:
    app.kubernetes.io/name: cfm
    app.kubernetes.io/component: api
spec:
  type: ClusterIP
  selector:
    app.kubernetes.io/name: cfm
  ports:
    - name: http
      port: 80
      targetPort: http
      protocol: TCP
---
# The metrics port (9090, no API keys) on a headless Service of its own, so that the API's
# Service never exposes it: Prometheus scrapes every pod through it (a ServiceMonitor selects
# `app.kubernetes.io/component: metrics`; an annotation-based scrape job reads the annotations).
apiVersion: v1
kind: Service
metadata:
  name: cfm-metrics
  labels:
    app.kubernetes.io/name: cfm
    app.kubernetes.io/component: metrics
  annotations:
    prometheus.io/scrape: "true"
    prometheus.io/port: "9090"
    prometheus.io/path: /metrics
spec:
  clusterIP: None
  selector:
    app.kubernetes.io/name: cfm
  # Scrape a pod while it starts and while it drains, too.
  publishNotReadyAddresses: true
  ports:
    - name: metrics
      port: 9090
      targetPort: metrics
      protocol: TCP
