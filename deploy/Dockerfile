# The Parallax evaluation image: the release binary (the shipped model is built in), ONNX
# Runtime already fetched into its cache, Mesa's llvmpipe for headless GL, the plans and
# scenes. Pods need no network. Build from the repository root:
#   docker build -f deploy/Dockerfile -t registry.example.com/parallax:0.1.0 .
FROM rust:1.95-bookworm AS build
RUN apt-get update && apt-get install -y --no-install-recommends \
        python3-pip libegl1 libgl1-mesa-dri libgbm1 && rm -rf /var/lib/apt/lists/*
WORKDIR /src
COPY . .
RUN cargo build --release --locked
# The first learned run fetches the pinned ONNX Runtime wheel (SHA-256 checked) into the cache.
ENV PARALLAX_CACHE=/opt/parallax-cache
RUN target/release/parallax run scenes/box_ahead_2ms.toml --no-record --segmenter learned

FROM debian:bookworm-slim
RUN apt-get update && apt-get install -y --no-install-recommends \
        libegl1 libgl1-mesa-dri libgbm1 && rm -rf /var/lib/apt/lists/*
COPY --from=build /src/target/release/parallax /usr/local/bin/parallax
COPY --from=build /opt/parallax-cache /opt/parallax-cache
COPY --from=build /src/plans /parallax/plans
COPY --from=build /src/scenes /parallax/scenes
ENV PARALLAX_CACHE=/opt/parallax-cache PARALLAX_BACKEND=gl
WORKDIR /parallax
ENTRYPOINT ["parallax"]
