# Voluntary disruptions (node drains, cluster upgrades) evict one pod at a time while at least
# two stay ready.
apiVersion: policy/v1
kind: PodDisruptionBudget
metadata:
  name: cfm
  labels:
    app.kubernetes.io/name: cfm
spec:
  minAvailable: 2
  selector:
    matchLabels:
      app.kubernetes.io/name: cfm
