# rtxc in release, for the Kubernetes Jobs of deploy/k8s. Build from the repository root:
#
#   docker build -f deploy/docker/Dockerfile -t rtx:latest .
#
# The examples are copied to /opt/rtx/examples; the meshes they name (../../shared/scenes)
# are mounted at /opt/shared/scenes at run time.
FROM rust:1.95-bookworm AS build
WORKDIR /src
COPY . .
RUN cargo build --release --locked -p rtxc

FROM debian:bookworm-slim
# libvulkan1 lets `--backend spirv` find a driver when one is mounted; the CPU backends need
# nothing beyond libc.
RUN apt-get update && apt-get install -y --no-install-recommends libvulkan1 \
    && rm -rf /var/lib/apt/lists/*
COPY --from=build /src/target/release/rtxc /usr/local/bin/rtxc
COPY examples /opt/rtx/examples
WORKDIR /work
ENTRYPOINT ["rtxc"]
