# cfm serve, three replicas or more (cfm-hpa.yaml), sharing NATS JetStream (deploy/k8s/README.md).
# No namespace here: `kubectl apply -n NAMESPACE -f deploy/k8s/`.
apiVersion: apps/v1
kind: Deployment
metadata:
  name: cfm
  labels:
    app.kubernetes.io/name: cfm
    app.kubernetes.io/component: api
spec:
  replicas: 3                      # the HPA's minimum; it owns the count once applied
  revisionHistoryLimit: 5
  selector:
    matchLabels:
      app.kubernetes.io/name: cfm
  strategy:
    type: RollingUpdate
    rollingUpdate:
      maxSurge: 25%
      maxUnavailable: 0            # a rollout never drops below the current capacity
  template:
    metadata:
      labels:
        app.kubernetes.io/name: cfm
        app.kubernetes.io/component: api
      annotations:
        # For a Prometheus that discovers pods by annotation; see also the cfm-metrics Service.
        prometheus.io/scrape: "true"
        prometheus.io/port: "9090"
        prometheus.io/path: /metrics
    spec:
      # preStop (5 s) + CFM_GRACE (30 s) + 10 s to answer the rest and close the NATS
      # connection. The countdown starts with preStop.
      terminationGracePeriodSeconds: 45
      # A Service named `cfm` would otherwise inject CFM_PORT, CFM_SERVICE_HOST, ... into the
      # container, a prefix the server reads its settings from.
      enableServiceLinks: false
      automountServiceAccountToken: false
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001           # the image's user
        runAsGroup: 10001
        fsGroup: 10001
        seccompProfile:
          type: RuntimeDefault
      topologySpreadConstraints:
        - maxSkew: 1
          topologyKey: kubernetes.io/hostname
          whenUnsatisfiable: ScheduleAnyway
          labelSelector:
            matchLabels:
              app.kubernetes.io/name: cfm
        - maxSkew: 1
          topologyKey: topology.kubernetes.io/zone
          whenUnsatisfiable: ScheduleAnyway
          labelSelector:
            matchLabels:
              app.kubernetes.io/name: cfm
      containers:
        - name: cfm
          image: cfm:latest        # the image built from the repository's Dockerfile, in your registry
          imagePullPolicy: IfNotPresent
          args: ["serve"]
          ports:
            - name: http
              containerPort: 8080
            - name: metrics
              containerPort: 9090
          env:
            - name: CFM_ADDR
              value: "0.0.0.0:8080"
            - name: CFM_METRICS_ADDR
              value: "0.0.0.0:9090"
            - name: CFM_NATS_URL
              value: "nats://nats.nats.svc:4222"   # Helm release `nats` in namespace `nats`
            - name: CFM_NATS_PREFIX
              value: "cfm"
            - name: CFM_REPLICA_NAME                 # this pod's name in job records
              valueFrom:
                fieldRef:
                  fieldPath: metadata.name
            - name: CFM_NATS_REPLICAS
              value: "3"                           # one copy per NATS server of the cluster
            - name: CFM_NATS_MAX_AGE
              value: "2592000"                     # 30 days
            - name: CFM_NATS_MESH_BYTES
              value: "8589934592"                  # 8 GiB
            - name: CFM_NATS_BASIS_BYTES
              value: "34359738368"                 # 32 GiB
            - name: CFM_NATS_RESULT_BYTES
              value: "4294967296"                  # 4 GiB
            - name: CFM_JOB_WORKERS
              value: "2"                           # one job per CPU of the limit below
            - name: CFM_JOB_ACK_WAIT
              value: "30"
            - name: CFM_WORKERS
              value: "2"
            - name: CFM_QUEUE
              value: "16"
            - name: CFM_THREADS
              value: "1"
            # Memory within the 3Gi limit (README.md, sizing): 768 MiB of bases + 256 MiB of
            # meshes + the 512 MiB body budget + two running jobs.
            - name: CFM_CACHE_BYTES
              value: "805306368"                   # 768 MiB of bases in memory
            - name: CFM_BODY_BUDGET
              value: "536870912"
            - name: CFM_STORE_BYTES
              value: "268435456"                   # 256 MiB of meshes in memory
            - name: CFM_CACHE_DIR
              value: "/var/cache/cfm"              # the `cache` emptyDir
            - name: CFM_CACHE_DIR_BYTES
              value: "3221225472"                  # 3 GiB: below the emptyDir's 4Gi sizeLimit
            - name: CFM_DEADLINE
              value: "120"
            - name: CFM_GRACE
              value: "30"
            # Behind an ingress controller every request comes from a few addresses.
            - name: CFM_MAX_CONNECTIONS
              value: "1024"
            - name: CFM_MAX_CONNECTIONS_PER_ADDRESS
              value: "1024"
            - name: CFM_LOG_FORMAT
              value: "json"
            # API keys (CFM_API_KEYS): the server wants a key file of mode 600 owned by its user,
            # which a Secret volume is not; README.md shows the init container that copies it.
          resources:
            requests:
              cpu: "2"
              memory: 3Gi
              ephemeral-storage: 1Gi
            limits:
              cpu: "2"
              memory: 3Gi
              ephemeral-storage: 5Gi
          # Up to 2 minutes to start: connecting to NATS, creating or binding the buckets.
          startupProbe:
            httpGet:
              path: /healthz
              port: http
            periodSeconds: 2
            timeoutSeconds: 2
            failureThreshold: 60
          # The process answers: restart it when it does not, three times in a row.
          livenessProbe:
            httpGet:
              path: /healthz
              port: http
            periodSeconds: 10
            timeoutSeconds: 3
            failureThreshold: 3
          # 503 while NATS is unreachable, while the server is stopping and while it is
          # saturated: the Service sends requests only to pods that answer 200.
          readinessProbe:
            httpGet:
              path: /readyz
              port: http
            periodSeconds: 5
            timeoutSeconds: 3
            failureThreshold: 2
            successThreshold: 1
          lifecycle:
            # Endpoints and proxies drop a deleted pod a few seconds late: keep serving until
            # they have, then SIGTERM. (The image is Debian slim, so /bin/sleep exists.)
            preStop:
              exec:
                command: ["/bin/sleep", "5"]
          securityContext:
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
            capabilities:
              drop: ["ALL"]
          volumeMounts:
            - name: tmp
              mountPath: /tmp
            - name: cache
              mountPath: /var/cache/cfm
      volumes:
        - name: tmp
          emptyDir:
            sizeLimit: 256Mi
        # The local disk cache of bases in front of the shared cfm-bases bucket. Not kept
        # across pods; the shared data lives in NATS.
        - name: cache
          emptyDir:
            sizeLimit: 4Gi
