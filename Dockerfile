# The image the Kubernetes manifests of deploy/k8s/ run (docs/overnight.md,
# "Kubernetes"): grindmc built with the overnight profile, the studies of
# this repository under /work/studies (the manifests' paths are relative to
# /work). Build and push it once per grindmc version; every shard and the
# merge must run the same one (merge refuses shards of another results
# revision):
#
#   docker build -t registry.example/grindmc:0.1 . && docker push registry.example/grindmc:0.1
#
# tests/clients/check_k8s.py checks it against the manifests in CI.

FROM rust:1.89-bookworm AS build
WORKDIR /src
COPY . .
RUN cargo install --locked --path . --profile overnight --root /opt/grindmc

FROM debian:bookworm-slim
# Mesa's software Vulkan driver: `--backend auto` runs the CPU engine
# without it too; on GPU nodes the NVIDIA container toolkit mounts the
# driver's Vulkan loader.
RUN apt-get update \
 && apt-get install -y --no-install-recommends mesa-vulkan-drivers \
 && rm -rf /var/lib/apt/lists/*
COPY --from=build /opt/grindmc/bin/grindmc /usr/local/bin/grindmc
COPY studies /work/studies
WORKDIR /work
USER 1000:1000
CMD ["grindmc", "--help"]
