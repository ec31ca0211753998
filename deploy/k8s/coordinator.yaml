# The coordinator: takes jobs (grasp plan --coordinator URL) and shards them over the workers.
# A StatefulSet of one: its job store (every job, each finished shard, each result) lives on a
# PersistentVolumeClaim that follows the pod, so a restarted or rescheduled coordinator
# resumes its jobs where they were.
apiVersion: apps/v1
kind: StatefulSet
metadata:
  name: grasp-coordinator
  namespace: grasp
  labels:
    app.kubernetes.io/name: grasp-coordinator
    app.kubernetes.io/part-of: grasp
spec:
  # One store, one coordinator: a second one on the same store would refuse to start.
  replicas: 1
  serviceName: grasp-coordinator
  selector:
    matchLabels:
      app.kubernetes.io/name: grasp-coordinator
  template:
    metadata:
      labels:
        app.kubernetes.io/name: grasp-coordinator
        app.kubernetes.io/part-of: grasp
      # Prometheus' annotation-based discovery (or the ServiceMonitor in
      # docs/operations.md with the Prometheus operator).
      annotations:
        prometheus.io/scrape: "true"
        prometheus.io/port: "9090"
        prometheus.io/path: "/metrics"
    spec:
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        runAsGroup: 10001
        # The claim's files belong to the image's user.
        fsGroup: 10001
      # SIGTERM: the coordinator refuses new jobs, lets the shards in flight land
      # (--shutdown-grace 20 s) and exits before the kubelet's SIGKILL.
      terminationGracePeriodSeconds: 30
      containers:
        - name: coordinator
          image: grasp:local
          imagePullPolicy: IfNotPresent
          command: ["/usr/local/bin/grasp"]
          args:
            - "coordinator"
            - "--listen"
            - "0.0.0.0:50050"
            - "--workers-dns"
            - "$(GRASP_WORKERS_DNS)"
            - "--shard-deadline"
            - "$(GRASP_SHARD_DEADLINE)"
            - "--shard-attempts"
            - "$(GRASP_SHARD_ATTEMPTS)"
            - "--resolve-timeout"
            - "$(GRASP_WORKER_WAIT)"
            - "--store"
            - "/var/lib/grasp/jobs.sqlite"
            # The job page (it needs the token) and the metrics (scraped in the cluster).
            - "--http-listen"
            - "0.0.0.0:8080"
            - "--metrics-listen"
            - "0.0.0.0:9090"
          env:
            - name: GRASP_WORKERS_DNS
              valueFrom:
                configMapKeyRef: {name: grasp-config, key: GRASP_WORKERS_DNS}
            - name: GRASP_SHARD_DEADLINE
              valueFrom:
                configMapKeyRef: {name: grasp-config, key: GRASP_SHARD_DEADLINE}
            - name: GRASP_SHARD_ATTEMPTS
              valueFrom:
                configMapKeyRef: {name: grasp-config, key: GRASP_SHARD_ATTEMPTS}
            - name: GRASP_WORKER_WAIT
              valueFrom:
                configMapKeyRef: {name: grasp-config, key: GRASP_WORKER_WAIT}
            # Sent to the workers, and required from clients.
            - name: GRASP_TOKEN
              valueFrom:
                secretKeyRef: {name: grasp-token, key: token}
          ports:
            - name: grpc
              containerPort: 50050
              protocol: TCP
            - name: http
              containerPort: 8080
              protocol: TCP
            - name: metrics
              containerPort: 9090
              protocol: TCP
          readinessProbe:
            grpc: {port: 50050}
            periodSeconds: 5
          livenessProbe:
            grpc: {port: 50050}
            initialDelaySeconds: 5
            periodSeconds: 10
          resources:
            # The coordinator folds shard results; it computes little but holds jobs in memory.
            requests: {cpu: 500m, memory: 256Mi}
            limits: {cpu: "2", memory: 2Gi}
          volumeMounts:
            - name: store
              mountPath: /var/lib/grasp
          securityContext:
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
            capabilities: {drop: ["ALL"]}
  volumeClaimTemplates:
    - metadata:
        name: store
        labels:
          app.kubernetes.io/name: grasp-coordinator
          app.kubernetes.io/part-of: grasp
      spec:
        accessModes: ["ReadWriteOnce"]
        resources:
          requests: {storage: 1Gi}
---
apiVersion: v1
kind: Service
metadata:
  name: grasp-coordinator
  namespace: grasp
  labels:
    app.kubernetes.io/name: grasp-coordinator
    app.kubernetes.io/part-of: grasp
spec:
  selector:
    app.kubernetes.io/name: grasp-coordinator
  ports:
    - name: grpc
      port: 50050
      targetPort: grpc
    - name: http
      port: 8080
      targetPort: http
    - name: metrics
      port: 9090
      targetPort: metrics
