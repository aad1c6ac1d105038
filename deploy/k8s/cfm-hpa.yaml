# Scales cfm from 3 to 100 pods on the depth of the shared work queue and on CPU.
#
# `cfm_jobs_queued` is an External metric: the Kubernetes external metrics API serves it from
# Prometheus through prometheus-adapter, with the rule in monitoring/prometheus-adapter-rule.yaml
# (deploy/k8s/README.md). It counts the jobs not yet delivered to a worker; every replica reports
# the depth of the one shared stream, so the rule takes the max over pods, not the sum. With an
# AverageValue target the HPA wants ceil(queued / 4) pods: 4 jobs waiting per pod.
apiVersion: autoscaling/v2
kind: HorizontalPodAutoscaler
metadata:
  name: cfm
  labels:
    app.kubernetes.io/name: cfm
spec:
  scaleTargetRef:
    apiVersion: apps/v1
    kind: Deployment
    name: cfm
  minReplicas: 3
  maxReplicas: 100
  metrics:
    - type: External
      external:
        metric:
          name: cfm_jobs_queued
        target:
          type: AverageValue
          averageValue: "4"
    # Synchronous requests (/spectrum, /fmap, ...) use CPU without queueing a job.
    - type: Resource
      resource:
        name: cpu
        target:
          type: Utilization
          averageUtilization: 75
  behavior:
    scaleUp:
      stabilizationWindowSeconds: 0
      selectPolicy: Max
      policies:
        - type: Percent
          value: 100
          periodSeconds: 30
        - type: Pods
          value: 4
          periodSeconds: 30
    # Slowly down: a pod that stops hands its running jobs back, to be computed again elsewhere.
    scaleDown:
      stabilizationWindowSeconds: 300
      selectPolicy: Min
      policies:
        - type: Percent
          value: 10
          periodSeconds: 60
