# The navchat image: every server, the trainer and the `navchat` CLI on Debian 12, with the built-in world
# generated into /opt/navchat/world. No ENTRYPOINT: compose and Kubernetes give each container its command.
#   docker build -f deploy/container/Dockerfile -t navchat:dev .        (from the repository root)
#   podman build -f deploy/container/Dockerfile -t navchat:dev .
# Both stages start from the same Debian image, so the libraries copied from the build stage match the
# runtime's C library exactly.
ARG DEBIAN=docker.io/library/debian:12-slim

FROM ${DEBIAN} AS build
# deploy/install-deps.sh's build packages (not chromium, nodejs, tmux, the Python modules or the deploy-test tools).
RUN apt-get update -qq \
 && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends \
      build-essential cmake ninja-build pkg-config \
      libabsl-dev libsimdjson-dev nlohmann-json3-dev libcli11-dev libeigen3-dev \
      libgtest-dev libgmock-dev libbenchmark-dev \
      libgrpc++-dev protobuf-compiler-grpc libprotobuf-dev protobuf-compiler \
      libopencv-dev libgoogle-glog-dev libspdlog-dev libcpp-httplib-dev \
      libtorch-dev libopenblas0-pthread libgloo-dev \
 && rm -rf /var/lib/apt/lists/*
WORKDIR /src
# Only what the build reads (every folder the top-level CMakeLists.txt adds); never build/ or ../shared.
COPY CMakeLists.txt ./
COPY proto proto
COPY simulator simulator
COPY rpc rpc
COPY sim_client sim_client
COPY server server
COPY engine engine
COPY agents agents
COPY clients clients
COPY tests tests
COPY bench bench
COPY deploy deploy
ARG JOBS=2
RUN cmake -S . -B /build -G Ninja -DCMAKE_BUILD_TYPE=Release \
 && cmake --build /build -j "${JOBS}" --target \
      navchat-sim navchat-coordinator navchat-navigator navchat-guide navchat-train navchat
# /out is the runtime image's file tree: the binaries, the shared libraries they load (ldd, symlinks
# resolved; the C library and the loader come with the runtime image) and the built-in world.
RUN set -eu; \
    mkdir -p /out/usr/local/bin /out/usr/local/lib/navchat /out/etc/ld.so.conf.d /out/opt/navchat; \
    cp /build/server/navchat-sim /build/server/navchat-coordinator \
       /build/agents/navchat-navigator /build/agents/navchat-guide /build/agents/navchat-train \
       /build/clients/navchat /out/usr/local/bin/; \
    strip --strip-unneeded /out/usr/local/bin/*; \
    ldd /out/usr/local/bin/* | awk '$2 == "=>" && $3 ~ /^\// {print $3}' | sort -u \
      | grep -Ev '/(libc|libm|libdl|libpthread|librt|libresolv|ld-linux-x86-64)\.so' \
      | xargs -r cp -L -t /out/usr/local/lib/navchat/; \
    echo /usr/local/lib/navchat > /out/etc/ld.so.conf.d/navchat.conf; \
    /out/usr/local/bin/navchat world generate --out /out/opt/navchat/world > /dev/null

FROM ${DEBIAN} AS runtime
COPY --from=build /out/ /
# A fixed uid so Kubernetes' runAsUser/fsGroup can name it; results/ is where compose's volume mounts
# (a new volume takes the folder's owner).
RUN ldconfig \
 && useradd --uid 10001 --user-group --home-dir /var/lib/navchat --create-home --shell /usr/sbin/nologin navchat \
 && install -d -o navchat -g navchat /var/lib/navchat/results \
 && for b in /usr/local/bin/navchat*; do "$b" --help > /dev/null; done  # every library resolves
USER 10001:10001
WORKDIR /var/lib/navchat
# gRPC ports (sim, navigator, guide, coordinator), the plaintext health port, Prometheus /metrics.
EXPOSE 50051 50052 50053 50054 8081 9464
