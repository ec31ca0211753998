# Settings of the deployment. The containers take them as environment variables and pass them
# on as flags ("$(NAME)" in their args), so every value here is a flag value of the programs.
apiVersion: v1
kind: ConfigMap
metadata:
  name: grasp-config
  namespace: grasp
data:
  # Threads per worker pod: match the pod's CPU limit.
  GRASP_WORKER_THREADS: "1"
  # Shards one worker computes at once; more are refused (RESOURCE_EXHAUSTED) and go elsewhere.
  GRASP_WORKER_MAX_CONCURRENT_SHARDS: "2"
  # The headless service that resolves to every ready worker pod.
  GRASP_WORKERS_DNS: "grasp-worker.grasp.svc.cluster.local:50051"
  # Seconds a shard may take on one worker before it is retried elsewhere.
  GRASP_SHARD_DEADLINE: "60"
  # Attempts per shard before a job fails.
  GRASP_SHARD_ATTEMPTS: "4"
  # Seconds a job waits for its first healthy worker (pods still starting).
  GRASP_WORKER_WAIT: "300"
