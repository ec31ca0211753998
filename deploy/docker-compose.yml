# One coordinator and N workers: docker-compose -f deploy/docker-compose.yml up -d --scale worker=N
# The coordinator finds the workers through the service name's DNS (every replica's address).
# Build the image first: deploy/build-image.sh (no registry needed) or
# docker build -f deploy/Dockerfile -t grasp:local .
#
# Security: the coordinator is published on the host's loopback only (GRASP_PUBLISH_ADDRESS to
# widen it, deliberately). Set GRASP_TOKEN (in the environment or an .env file beside this
# one) and the coordinator and every worker require it as a bearer token; clients pass the
# same GRASP_TOKEN. See deploy/README.md.
version: "3.8"
services:
  worker:
    image: ${GRASP_IMAGE:-grasp:local}
    command: ["--listen", "0.0.0.0:50051", "--threads", "1"]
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
    command: ["--listen", "0.0.0.0:50050", "--workers-dns", "worker:50051", "--store", "/var/lib/grasp/jobs.sqlite"]
    volumes:
      - store:/var/lib/grasp
    environment:
      GRASP_TOKEN: ${GRASP_TOKEN:-}
    ports:
      - "${GRASP_PUBLISH_ADDRESS:-127.0.0.1}:${GRASP_COORDINATOR_PORT:-50050}:50050"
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
