# Runs the cfm service with resource limits and a persistent eigenbasis cache.
#   docker compose -f docker/compose.yaml up --build
# then, from the host: docker/client.sh http://127.0.0.1:8080 source.off target.off
services:
  cfm:
    build:
      context: ..
      dockerfile: Dockerfile
    image: cfm:latest
    ports:
      # Published on the host's loopback only; put a TLS proxy in front to serve a network.
      - "127.0.0.1:8080:8080"
    environment:
      CFM_ADDR: "0.0.0.0:8080"
      CFM_WORKERS: "2"
      CFM_QUEUE: "16"
      CFM_CACHE_BYTES: "1073741824"      # in-memory eigenbasis cache: 1 GiB
      CFM_STORE_BYTES: "268435456"       # uploaded meshes: 256 MiB
      CFM_CACHE_DIR: "/var/cache/cfm"    # persistent eigenbases (the volume below)
      CFM_DEADLINE: "120"
      CFM_GRACE: "30"
      CFM_LOG_FORMAT: "json"
      # API keys: mount a file of `ROLE KEY` lines, owned by uid 10001 with mode 600, and name
      # it here (without it every client that reaches the port may do everything):
      # CFM_API_KEYS: "/run/cfm/keys"
    volumes:
      - cfm-cache:/var/cache/cfm
    # Let a running job finish: SIGTERM, then up to CFM_GRACE before the engine kills.
    stop_signal: SIGTERM
    stop_grace_period: 40s
    deploy:
      resources:
        limits:
          cpus: "2"
          memory: 3g
    restart: unless-stopped

volumes:
  cfm-cache:
