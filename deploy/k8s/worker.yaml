# The stateless workers: scale with `kubectl -n grasp scale deployment/grasp-worker --replicas=N`.
# The headless service resolves to every ready pod, which is how the coordinator finds them.
apiVersion: apps/v1
kind: Deployment
metadata:
  name: grasp-worker
  namespace: grasp
  labels:
    app.kubernetes.io/name: grasp-worker
    app.kubernetes.io/part-of: grasp
spec:
  replicas: 4
  selector:
    matchLabels:
      app.kubernetes.io/name: grasp-worker
  template:
    metadata:
      labels:
        app.kubernetes.io/name: grasp-worker
        app.kubernetes.io/part-of: grasp
      annotations:
        prometheus.io/scrape: "true"
        prometheus.io/port: "9091"
        prometheus.io/path: "/metrics"
    spec:
      # In-flight shards finish on SIGTERM; the coordinator retries anything cut short.
      terminationGracePeriodSeconds: 30
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        runAsGroup: 10001
      containers:
        - name: worker
          image: grasp:local
          imagePullPolicy: IfNotPresent
          command: ["/usr/local/bin/grasp-worker"]
          args:
            - "--listen"
            - "0.0.0.0:50051"
            - "--threads"
            - "$(GRASP_WORKER_THREADS)"
            - "--max-concurrent-shards"
            - "$(GRASP_WORKER_MAX_CONCURRENT_SHARDS)"
            - "--metrics-listen"
            - "0.0.0.0:9091"
          env:
            - name: GRASP_WORKER_THREADS
              valueFrom:
                configMapKeyRef: {name: grasp-config, key: GRASP_WORKER_THREADS}
            - name: GRASP_WORKER_MAX_CONCURRENT_SHARDS
              valueFrom:
                configMapKeyRef: {name: grasp-config, key: GRASP_WORKER_MAX_CONCURRENT_SHARDS}
            # Every EvaluateShard call must carry this bearer token (health needs none).
            - name: GRASP_TOKEN
              valueFrom:
                secretKeyRef: {name: grasp-token, key: token}
          ports:
            - name: grpc
              containerPort: 50051
              protocol: TCP
            - name: metrics
              containerPort: 9091
              protocol: TCP
          readinessProbe:
            grpc: {port: 50051}
            periodSeconds: 5
          livenessProbe:
            grpc: {port: 50051}
            initialDelaySeconds: 5
            periodSeconds: 10
            failureThreshold: 3
          resources:
            requests: {cpu: "1", memory: 128Mi}
            limits: {cpu: "1", memory: 1Gi}
          securityContext:
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
            capabilities: {drop: ["ALL"]}
---
apiVersion: v1
kind: Service
metadata:
  name: grasp-worker
  namespace: grasp
  labels:
    app.kubernetes.io/name: grasp-worker
    app.kubernetes.io/part-of: grasp
spec:
  # Headless: the name resolves to the ready pods themselves, not to one virtual address.
  clusterIP: None
  selector:
    app.kubernetes.io/name: grasp-worker
  ports:
    - name: grpc
      port: 50051
      targetPort: grpc
