# The runtime image from source, where Docker Hub is reachable (run from the repository's
# top directory):
#   docker build -f deploy/docker/Dockerfile -t nanomrac/runtime .
# Stage 1 builds with deploy/nanomrac.sh build (the quick start's packages and CMake);
# stage 2 is bookworm with only runtime-packages.txt and stage.sh's files: the same image
# as Dockerfile.prebuilt on the local base (deploy/docker/make_base_image.sh). BASE may
# name another bookworm image (a mirror's, or the local base).
ARG BASE=debian:bookworm
FROM ${BASE} AS build
COPY . /src
RUN BUILD_DIR=/build NO_DEPLOY_PACKAGES=1 \
      NANOMRAC_TARGETS="mrac mrac-loop mrac-estimator mrac-plant mrac-recorder mrac-gateway" \
      /src/deploy/nanomrac.sh build && /src/deploy/docker/stage.sh /build /stage

FROM ${BASE}
COPY deploy/docker/runtime-packages.txt /tmp/runtime-packages.txt
RUN apt-get update && DEBIAN_FRONTEND=noninteractive apt-get install -y --no-install-recommends \
      $(grep -v -E '^\s*(#|$)' /tmp/runtime-packages.txt) && \
    rm -rf /var/lib/apt/lists/* /var/cache/apt/* /tmp/runtime-packages.txt /usr/share/doc/* /usr/share/man/*
COPY --from=build /stage/rootfs/ /
ENV NANOMRAC_DDS_PROFILES=/opt/nanomrac/dds/profiles.xml \
    NANOMRAC_HEALTH_FILE=/run/nanomrac/health
LABEL org.opencontainers.image.title="nanomrac" \
      org.opencontainers.image.description="nanomrac services: mrac-loop, -estimator, -plant, -recorder, -gateway, mrac"
WORKDIR /var/lib/nanomrac
CMD ["mrac", "--help"]
