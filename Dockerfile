# syntax=docker/dockerfile:1
# Multi-stage build of the cfm service.
#
# Stage 1 compiles the dependencies from the manifests alone (a placeholder crate), so that
# layer stays cached until Cargo.toml or Cargo.lock change; stage 2 compiles the crate itself.
# The runtime stage is Debian slim with the one binary, run as an unprivileged user.
# docker/smoke.sh runs the same build command and the same start command (it reads the ENV,
# ENTRYPOINT and CMD lines below) outside Docker in CI, so a wrong path or flag fails there.
FROM rust:1.95-slim-bookworm AS builder
# meshoptimizer (the proxies of large meshes) is C++, built by the meshopt crate.
RUN apt-get update \
    && apt-get install -y --no-install-recommends g++ \
    && rm -rf /var/lib/apt/lists/*
WORKDIR /src
COPY Cargo.toml Cargo.lock ./
RUN mkdir -p src \
    && printf 'fn main() {}\n' > src/main.rs \
    && : > src/lib.rs \
    && cargo build --release --locked \
    && rm -rf src
COPY src ./src
COPY openapi ./openapi
# The viewer's page, script and three.js bundle, embedded in the binary.
COPY viewer/src ./viewer/src
COPY viewer/assets ./viewer/assets
RUN touch src/main.rs src/lib.rs && cargo build --release --locked

FROM debian:bookworm-slim
RUN useradd --system --uid 10001 --home-dir /var/lib/cfm --create-home cfm \
    && mkdir -p /var/cache/cfm && chown cfm /var/cache/cfm
COPY --from=builder /src/target/release/cfm /usr/local/bin/cfm
ENV CFM_ADDR=0.0.0.0:8080 \
    CFM_CACHE_DIR=/var/cache/cfm \
    CFM_LOG_FORMAT=json \
    CFM_HEALTHCHECK_URL=http://127.0.0.1:8080/healthz
VOLUME ["/var/cache/cfm"]
EXPOSE 8080
USER 10001
STOPSIGNAL SIGTERM
HEALTHCHECK --interval=10s --timeout=4s --start-period=5s --retries=3 \
    CMD ["/usr/local/bin/cfm", "healthcheck"]
ENTRYPOINT ["/usr/local/bin/cfm"]
CMD ["serve"]
