# The Dense Object Nets server on Debian 12 (CPU). Build from the repository root:
#   docker build -f docker/Dockerfile -t don-server .
# The package list is the setup script's own (scripts/packages.txt), so the two cannot drift.
# CUDA variant: replace libtorch-dev with a CUDA build of LibTorch 1.13 (a drop-in for
# find_package(Torch)) on an nvidia/cuda base image and run with --gpus all.
FROM debian:12
ENV DEBIAN_FRONTEND=noninteractive
COPY scripts/packages.txt /tmp/packages.txt
RUN apt-get update && \
    apt-get install -y --no-install-recommends $(grep -v '^\s*#' /tmp/packages.txt) && \
    rm -rf /var/lib/apt/lists/*
COPY . /src
WORKDIR /src
RUN cmake -S . -B build -DCMAKE_BUILD_TYPE=Release && cmake --build build -j2
EXPOSE 50051
VOLUME /data
# Listen on all interfaces inside the container; publish the port to loopback on the host.
CMD ["build/server/don_server", "--address", "0.0.0.0:50051", "--data_dir", "/data", "--robot", "sim"]
