# One coordinator and N workers: docker-compose -f deploy/docker-compose.yml up -d --scale worker=N
# The coordinator finds the workers through the service name's DNS (every replica's address).
# Build the image first: deploy/build-image.sh (no registry needed) or
# docker build -f deploy/Dockerfile -t grasp:local .
#
# Security: the coordinator's API, job page and metrics are published on the host's loopback
# only (GRASP_PUBLISH_ADDRESS to widen them, deliberately). Set GRASP_TOKEN (in the environment
# or an .env file beside this one) and the coordinator, its page and every worker require it
# as a bearer token; clients pass the same GRASP_TOKEN. Inside the project's network the
# coordinator listens on all of its container's addresses, which it refuses to do without a
# token unless told: GRASP_INSECURE_NO_AUTH (default true here, as nothing is published
# beyond loopback) tells it; set it to false whenever you widen GRASP_PUBLISH_ADDRESS.
# See deploy/README.md.
#
# Operators: the job page at http://127.0.0.1:${GRASP_PAGE_PORT:-8080}/#token=TOKEN, the
# coordinator's metrics at http://127.0.0.1:${GRASP_METRICS_PORT:-9090}/metrics, each
# worker's at worker:9091/metrics inside the network (docs/operations.md).
version: "3.8"
services:
  worker:
    image: ${GRASP_IMAGE:-grasp:local}
    command: ["--listen", "0.0.0.0:50051", "--threads", "1", "--metrics-listen", "0.0.0.0:9091"]
    environment:
      GRASP_TOKEN: ${GRASP_TOKEN:-}
    healthcheck:
      test: ["CMD", "/usr/local/bin/grasp", "health", "127.0.0.1:50051"]
      interval: 5s
      timeout: 3s
      retries: 3
  coordinator:
    image: ${GRASP_IMAGE:-grasp:local}
    entrypoint: ["/usr/local/bin/grasp", "coordinator"]
    # The job store on a volume: jobs outlive the container (a restart resumes them).
    command: ["--listen", "0.0.0.0:50050", "--workers-dns", "worker:50051", "--store", "/var/lib/grasp/jobs.sqlite",
              "--http-listen", "0.0.0.0:8080", "--metrics-listen", "0.0.0.0:9090"]
    volumes:
      - store:/var/lib/grasp
    environment:
      GRASP_TOKEN: ${GRASP_TOKEN:-}
      GRASP_INSECURE_NO_AUTH: ${GRASP_INSECURE_NO_AUTH:-true}
    ports:
      - "${GRASP_PUBLISH_ADDRESS:-127.0.0.1}:${GRASP_COORDINATOR_PORT:-50050}:50050"
      - "${GRASP_PUBLISH_ADDRESS:-127.0.0.1}:${GRASP_PAGE_PORT:-8080}:8080"
      - "${GRASP_PUBLISH_ADDRESS:-127.0.0.1}:${GRASP_METRICS_PORT:-9090}:9090"
    depends_on:
      - worker
    healthcheck:
      test: ["CMD", "/usr/local/bin/grasp", "health", "127.0.0.1:50050"]
      interval: 5s
      timeout: 3s
      retries: 3
    # SIGTERM: refuse new jobs, let shards in flight land (--shutdown-grace, 20 s), exit.
    stop_grace_period: 30s
volumes:
  store:
