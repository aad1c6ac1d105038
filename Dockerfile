# Multi-stage build of the cfm binary. The dependency layer is built from the manifests alone,
# so it is cached until Cargo.toml or Cargo.lock change.
FROM rust:1.95-slim-bookworm AS builder
WORKDIR /src
COPY Cargo.toml Cargo.lock ./
RUN mkdir -p src && echo 'fn main() {}' > src/main.rs && echo '' > src/lib.rs \
    && cargo build --release --locked \
    && rm -rf src
COPY src ./src
RUN touch src/main.rs src/lib.rs && cargo build --release --locked

FROM debian:bookworm-slim
RUN useradd --system --uid 10001 cfm
COPY --from=builder /src/target/release/cfm /usr/local/bin/cfm
USER cfm
ENTRYPOINT ["/usr/local/bin/cfm"]
