# The Dense Object Nets server on Debian 12 (CPU). Build from the repository root:
#   docker build -f docker/Dockerfile -t don-server .
# The package list is the setup script's own (scripts/packages.txt), so the two cannot drift.
# CUDA variant (README, "GPU builds"; not built or run here, no GPU was available):
#   FROM nvidia/cuda:11.7.1-cudnn8-devel-ubuntu22.04 (or a Debian 12 image with the CUDA
#   toolkit), the same packages minus libtorch-dev, a CUDA LibTorch 1.13 unpacked to
#   /opt/libtorch, `cmake ... -DCMAKE_PREFIX_PATH=/opt/libtorch`, then
#   CMD [... "--torch_device", "cuda"] and `docker run --gpus all` (compose: deploy.resources.
#   reservations.devices with capabilities [gpu]).
FROM debian:12
ENV DEBIAN_FRONTEND=noninteractive
COPY scripts/packages.txt /tmp/packages.txt
RUN apt-get update && \
    apt-get install -y --no-install-recommends $(grep -v '^\s*#' /tmp/packages.txt) && \
    rm -rf /var/lib/apt/lists/*
COPY . /src
WORKDIR /src
RUN cmake -S . -B build -DCMAKE_BUILD_TYPE=Release && cmake --build build -j2
EXPOSE 50051 9464
VOLUME /data
# Listen on all interfaces inside the container; publish the ports to loopback on the host
# (docker run -p 127.0.0.1:50051:50051 -p 127.0.0.1:9464:9464). Plaintext without a token is
# allowed explicitly for that reason; give --token_file (and TLS) before publishing further.
# Several servers on one job queue (docs/scale.md): append --job_store=postgresql://USER@HOST/DB
# and --server_id=NAME (the packages above include libpq-dev; `postgresql` is there for tests).
CMD ["build/server/don_server", "--address", "0.0.0.0:50051", "--data_dir", "/data", "--robot", "sim", \
     "--metrics_address", "0.0.0.0:9464", "--allow_insecure_remote", "true"]
