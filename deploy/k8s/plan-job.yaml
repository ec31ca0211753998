# A one-shot run inside the cluster: plan a bundled example through the coordinator and print
# the summary (kubectl -n grasp logs job/grasp-plan). Not part of kustomization.yaml; apply it
# on its own once the deployment is up: kubectl apply -f deploy/k8s/plan-job.yaml
apiVersion: batch/v1
kind: Job
metadata:
  name: grasp-plan
  namespace: grasp
  labels:
    app.kubernetes.io/name: grasp-plan
    app.kubernetes.io/part-of: grasp
spec:
  backoffLimit: 2
  ttlSecondsAfterFinished: 3600
  template:
    metadata:
      labels:
        app.kubernetes.io/name: grasp-plan
        app.kubernetes.io/part-of: grasp
    spec:
      restartPolicy: Never
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        runAsGroup: 10001
      containers:
        - name: plan
          image: grasp:local
          imagePullPolicy: IfNotPresent
          command: ["/usr/local/bin/grasp"]
          args:
            - "plan"
            - "/work/examples/parts/l-bracket.json"
            - "-n"
            - "500"
            - "--out"
            - "/results/l-bracket"
            - "--coordinator"
            - "http://grasp-coordinator.grasp.svc.cluster.local:50050"
          env:
            - name: GRASP_TOKEN
              valueFrom:
                secretKeyRef: {name: grasp-token, key: token}
          volumeMounts:
            - name: results
              mountPath: /results
          resources:
            requests: {cpu: 100m, memory: 64Mi}
            limits: {cpu: "1", memory: 512Mi}
          securityContext:
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
            capabilities: {drop: ["ALL"]}
      volumes:
        # Replace with a PersistentVolumeClaim to keep result.json and the pictures.
        - name: results
          emptyDir: {}
