# Three cfm replicas sharing one NATS JetStream backend, behind nginx:
#   docker compose -f docker/compose.cluster.yaml up --build
# then, from the host: docker/client.sh http://127.0.0.1:8080 source.off target.off
#
#   127.0.0.1:8080 ─ nginx ─┬─ cfm-1 ─┐
#                           ├─ cfm-2 ─┼─ nats (JetStream: cfm-meshes, cfm-bases, cfm-results,
#                           └─ cfm-3 ─┘        KV cfm-jobs, work queue cfm-work)
#
# A file of its own (not a profile of compose.yaml), so that compose.yaml keeps running the single
# replica exactly as before and the two never fight over port 8080; see docker/README.md.
# Needs Docker Compose 2.23 or newer (`configs: content:` and `build: dockerfile_inline:`).
name: cfm-cluster

# The settings the three replicas share (YAML anchors; compose ignores top-level `x-` keys).
x-cfm: &cfm
  build:
    context: ..
    dockerfile: Dockerfile
  image: cfm:latest
  environment:
    CFM_ADDR: "0.0.0.0:8080"
    CFM_METRICS_ADDR: "0.0.0.0:9090"   # /metrics and the probes without keys
    CFM_NATS_URL: "nats://nats:4222"
    CFM_NATS_PREFIX: "cfm"             # cfm-meshes, cfm-bases, cfm-results, cfm-jobs, cfm-work
    CFM_NATS_REPLICAS: "1"             # one NATS server here; 3 on a three-server cluster
    CFM_NATS_MAX_AGE: "2592000"        # 30 days
    # Bucket caps. JetStream reserves them in its storage when the buckets are created: the
    # disk under the nats-data volume needs room for their sum (6 GiB) and some.
    CFM_NATS_MESH_BYTES: "1073741824"   # 1 GiB of uploaded meshes
    CFM_NATS_BASIS_BYTES: "4294967296"  # 4 GiB of eigenbases
    CFM_NATS_RESULT_BYTES: "1073741824" # 1 GiB of job results
    CFM_JOB_WORKERS: "2"               # jobs taken from cfm-work at once (one per CPU below)
    CFM_JOB_ACK_WAIT: "30"             # a job not acknowledged in time is handed to another replica
    CFM_WORKERS: "2"
    CFM_QUEUE: "16"
    # Memory within the 3 GiB limit: basis cache 768 MiB + meshes 256 MiB + body budget
    # 512 MiB + two running jobs of up to ~0.7 GB each (the shared buckets back the caches).
    CFM_CACHE_BYTES: "805306368"       # in-memory eigenbasis cache: 768 MiB
    CFM_STORE_BYTES: "268435456"       # meshes held in memory: 256 MiB
    CFM_CACHE_DIR: "/var/cache/cfm"    # this replica's own disk cache (its volume below)
    CFM_DEADLINE: "120"
    CFM_GRACE: "30"
    # Every request arrives from nginx's one address: the per-address cap must not be lower
    # than the total one.
    CFM_MAX_CONNECTIONS: "1024"
    CFM_MAX_CONNECTIONS_PER_ADDRESS: "1024"
    CFM_LOG_FORMAT: "json"
    # CFM_API_KEYS: "/run/cfm/keys"    # as in compose.yaml: mount the same key file in all three
  depends_on:
    nats:
      condition: service_healthy
  # SIGTERM: the replica stops taking jobs and new connections, finishes or hands back what it
  # runs within CFM_GRACE (30 s), then exits 0; the engine kills only after 45 s.
  stop_signal: SIGTERM
  stop_grace_period: 45s
  deploy:
    resources:
      limits:
        cpus: "2"
        memory: 3g
  restart: unless-stopped

services:
  nats:
    # The Alpine variant of the official image: the plain nats:2.10 image is built FROM scratch
    # and has no program a healthcheck could run. The command replaces the image's configuration
    # file, so the monitoring port (-m) and a fixed server name are given here.
    image: nats:2.10-alpine
    command: ["-js", "-sd", "/data", "-m", "8222", "--name", "cfm-nats"]
    volumes:
      - nats-data:/data
    ports:
      - "127.0.0.1:8222:8222"          # monitoring (/varz, /jsz) from the host only
    environment:
      GOMEMLIMIT: "900MiB"             # below the memory limit, so the Go runtime collects first
    healthcheck:
      # 200 once JetStream is up and its streams are current.
      test: ["CMD", "wget", "-q", "-O", "/dev/null", "http://127.0.0.1:8222/healthz"]
      interval: 5s
      timeout: 3s
      retries: 12
      start_period: 10s
    deploy:
      resources:
        limits:
          cpus: "1"
          memory: 1g
    restart: unless-stopped

  cfm-1:
    <<: *cfm
    hostname: cfm-1                    # the replica's name in job records: cfm-1 and its pid
    volumes:
      - cfm-1-cache:/var/cache/cfm
    ports:
      - "127.0.0.1:9091:9090"          # this replica's /metrics
  cfm-2:
    <<: *cfm
    hostname: cfm-2
    volumes:
      - cfm-2-cache:/var/cache/cfm
    ports:
      - "127.0.0.1:9092:9090"
  cfm-3:
    <<: *cfm
    hostname: cfm-3
    volumes:
      - cfm-3-cache:/var/cache/cfm
    ports:
      - "127.0.0.1:9093:9090"

  nginx:
    # nginx from Debian's packages; its configuration is the `nginx-conf` config below.
    build:
      context: .
      dockerfile_inline: |
        FROM debian:bookworm-slim
        RUN apt-get update \
            && apt-get install -y --no-install-recommends nginx \
            && rm -rf /var/lib/apt/lists/*
        EXPOSE 8080
        STOPSIGNAL SIGQUIT
        CMD ["nginx", "-g", "daemon off;"]
    image: cfm-nginx:bookworm
    configs:
      - source: nginx-conf
        target: /etc/nginx/nginx.conf
    ports:
      # Loopback only, as in compose.yaml; put TLS in front to serve a network.
      - "127.0.0.1:8080:8080"
    # nginx resolves the replicas' names once, at start: it starts after all three are healthy.
    depends_on:
      cfm-1:
        condition: service_healthy
      cfm-2:
        condition: service_healthy
      cfm-3:
        condition: service_healthy
    healthcheck:
      test: ["CMD", "bash", "-c", "exec 3<>/dev/tcp/127.0.0.1/8080 && printf 'GET /lb-healthz HTTP/1.0\\r\\n\\r\\n' >&3 && grep -q ' 200 ' <&3"]
      interval: 10s
      timeout: 3s
      retries: 3
    # SIGQUIT (the image's STOPSIGNAL) is nginx's graceful stop: requests under way finish.
    stop_grace_period: 40s
    deploy:
      resources:
        limits:
          cpus: "1"
          memory: 256m
    restart: unless-stopped

configs:
  nginx-conf:
    # Compose interpolates `$` in this text: every nginx variable is written `$$name`.
    content: |
      user www-data;
      worker_processes 2;
      error_log /dev/stderr warn;
      pid /run/nginx.pid;

      events {
        worker_connections 2048;
      }

      http {
        default_type application/octet-stream;
        server_tokens off;

        # The client's x-request-id, or nginx's own: the same id in this log and the replica's.
        map $$http_x_request_id $$cfm_request_id {
          ""      $$request_id;
          default $$http_x_request_id;
        }
        log_format cfm '$$remote_addr [$$time_local] "$$request" $$status $$body_bytes_sent '
                       'rt=$$request_time upstream=$$upstream_addr ustatus=$$upstream_status '
                       'urt=$$upstream_response_time id=$$cfm_request_id';
        access_log /dev/stdout cfm;

        upstream cfm {
          # Long /match requests: send each new one to the replica with the fewest under way.
          least_conn;
          # Passive health check: a replica that refuses or breaks a connection (one stopping
          # after SIGTERM, or restarting) is left out for 10 s.
          server cfm-1:8080 max_fails=1 fail_timeout=10s;
          server cfm-2:8080 max_fails=1 fail_timeout=10s;
          server cfm-3:8080 max_fails=1 fail_timeout=10s;
          keepalive 32;
          # Below the replicas' --header-timeout (10 s), after which they close an idle
          # kept-alive connection: nginx drops it first, so no request meets a closed one.
          keepalive_timeout 5s;
        }

        server {
          listen 8080;
          server_name _;

          # The service's --body-limit (192 MiB); a larger body is answered 413 here.
          client_max_body_size 192m;
          client_header_timeout 10s;
          client_body_timeout 60s;
          client_body_buffer_size 1m;   # larger bodies are spooled to a temporary file

          proxy_http_version 1.1;
          proxy_set_header Connection "";
          proxy_set_header Host $$host;
          proxy_set_header X-Forwarded-For $$proxy_add_x_forwarded_for;
          proxy_set_header X-Forwarded-Proto $$scheme;
          proxy_set_header X-Request-Id $$cfm_request_id;

          # The whole body is read before a replica is chosen: slow clients hold no replica
          # connection, and a retry can send the body again.
          proxy_request_buffering on;
          proxy_connect_timeout 3s;
          proxy_send_timeout 60s;
          # Synchronous /match: up to the service's 120 s deadline, then its own 504.
          proxy_read_timeout 180s;

          # Retry on the next replica only when the connection failed. Not on a timeout nor on
          # a 5xx answer, and, without `non_idempotent`, never a POST that already reached a
          # replica: that would run the same job twice.
          proxy_next_upstream error;
          proxy_next_upstream_tries 3;
          proxy_next_upstream_timeout 10s;

          location / {
            proxy_pass http://cfm;
          }

          location = /lb-healthz {
            access_log off;
            default_type text/plain;
            return 200 "ok\n";
          }
        }
      }

volumes:
  nats-data:
  cfm-1-cache:
  cfm-2-cache:
  cfm-3-cache:
