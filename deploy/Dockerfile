# The ordinary build, for machines that can pull base images:
#   docker build -f deploy/Dockerfile -t grasp:local .
# Machines without a registry: deploy/build-image.sh builds the same image FROM scratch.
FROM rust:1-bookworm AS build
WORKDIR /src
COPY . .
RUN cargo build --release --locked --bin grasp --bin grasp-worker

FROM debian:bookworm-slim
RUN useradd --uid 10001 --home-dir /work --create-home grasp \
    && mkdir -p /var/lib/grasp && chown 10001:10001 /var/lib/grasp
COPY --from=build /src/target/release/grasp /src/target/release/grasp-worker /usr/local/bin/
COPY --from=build /src/examples /work/examples
USER 10001:10001
WORKDIR /work
EXPOSE 50050 50051
HEALTHCHECK --interval=5s --timeout=3s --retries=3 CMD ["/usr/local/bin/grasp", "health", "127.0.0.1:50051"]
ENTRYPOINT ["/usr/local/bin/grasp-worker"]
CMD ["--listen", "0.0.0.0:50051"]
