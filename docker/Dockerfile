# weldvision: build on Debian 12 with OpenCV's -dev packages, run on Debian 12 slim with only
# the runtime libraries. It cannot be built on the development machines (no Docker engine);
# tests/e2e/packaging.rs checks its package list against scripts/install-deps.
FROM rust:1.95-bookworm AS build
# build-packages: the same list as PACKAGES in scripts/install-deps
RUN apt-get update && DEBIAN_FRONTEND=noninteractive apt-get install -y --no-install-recommends \
      libopencv-dev libjpeg62-turbo-dev clang libclang-dev pkg-config curl python3 ca-certificates nodejs npm \
    && rm -rf /var/lib/apt/lists/*
WORKDIR /src
COPY . .
RUN cargo build --release --bin weldvision && cp target/release/weldvision /usr/local/bin/weldvision

FROM debian:bookworm-slim
# runtime-packages: the OpenCV 4.6 libraries the binary links, and curl for the healthcheck
RUN apt-get update && DEBIAN_FRONTEND=noninteractive apt-get install -y --no-install-recommends \
      libopencv-core406 libopencv-imgproc406 libopencv-imgcodecs406 libopencv-calib3d406 \
      libopencv-features2d406 libopencv-flann406 libopencv-contrib406 libopencv-videoio406 \
      curl ca-certificates \
    && rm -rf /var/lib/apt/lists/* \
    && useradd --system --uid 10001 --home-dir /var/lib/weldvision --create-home weldvision
COPY --from=build /usr/local/bin/weldvision /usr/local/bin/weldvision
USER weldvision
ENV WELDVISION_ADDR=0.0.0.0:8080 WELDVISION_DATA=/var/lib/weldvision
VOLUME /var/lib/weldvision
EXPOSE 8080
HEALTHCHECK --interval=10s --timeout=3s --retries=3 CMD curl -fsS http://127.0.0.1:8080/healthz || exit 1
ENTRYPOINT ["weldvision"]
CMD ["serve"]
