# Palpate server image: build stage with the Rust toolchain, slim runtime stage.
#   docker build -f docker/Dockerfile -t palpate .
#   docker run --rm --network host palpate serve --scene launch_configs/scenes/box_indent.yaml --lan
FROM rust:1-bookworm AS build
# The plot backend links the system's fontconfig (through font-kit); DDS Security
# (RustDDS) links OpenSSL.
RUN apt-get update && apt-get install -y --no-install-recommends libfontconfig1-dev libfreetype-dev libssl-dev pkg-config \
    && rm -rf /var/lib/apt/lists/*
WORKDIR /src
COPY Cargo.toml Cargo.lock ./
COPY build.rs ./
COPY src ./src
COPY vendor ./vendor
# The message definitions are compiled in (recordings carry them as schemas).
COPY msg ./msg
COPY benches ./benches
RUN cargo build --release --locked --bin palpate

FROM debian:bookworm-slim
RUN apt-get update && apt-get install -y --no-install-recommends libfontconfig1 libssl3 fonts-dejavu-core ca-certificates \
    && rm -rf /var/lib/apt/lists/*
WORKDIR /opt/palpate
COPY --from=build /src/target/release/palpate /usr/local/bin/palpate
COPY launch_configs ./launch_configs
ENTRYPOINT ["palpate"]
CMD ["serve", "--scene", "launch_configs/scenes/box_rig.yaml", "--lan"]
