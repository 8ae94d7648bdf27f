# The simulator: 3 replicas sharing one token key (any replica resumes another's exported session) and one
# credentials file; a headless Service, so that clients' dns:///navchat-sim:50051 resolves to every pod and
# gRPC balances round_robin over them.
apiVersion: apps/v1
kind: Deployment
metadata:
  name: navchat-sim
  labels: {app.kubernetes.io/name: navchat-sim, app.kubernetes.io/part-of: navchat}
spec:
  replicas: 3
  selector:
    matchLabels: {app.kubernetes.io/name: navchat-sim}
  template:
    metadata:
      labels: {app.kubernetes.io/name: navchat-sim, app.kubernetes.io/part-of: navchat}
      annotations: {prometheus.io/scrape: "true", prometheus.io/port: "9464"}
    spec:
      # SIGTERM: NOT_SERVING on health for --drain-seconds (endpoints and clients move away), then
      # --shutdown-grace-seconds for calls in flight; the kubelet waits longer than both.
      terminationGracePeriodSeconds: 40
      securityContext: {runAsNonRoot: true, runAsUser: 10001, runAsGroup: 10001, fsGroup: 10001, seccompProfile: {type: RuntimeDefault}}
      topologySpreadConstraints:
      - maxSkew: 1
        topologyKey: kubernetes.io/hostname
        whenUnsatisfiable: ScheduleAnyway
        labelSelector:
          matchLabels: {app.kubernetes.io/name: navchat-sim}
      containers:
      - name: sim
        image: navchat
        imagePullPolicy: IfNotPresent
        command:
        - navchat-sim
        - --address=0.0.0.0:50051
        - --health-address=0.0.0.0:8081
        - --metrics-address=0.0.0.0:9464
        - --data=/opt/navchat/world  # the built-in world of the image; real data: a volume, --data=/data
        - --hidden-splits=val_unseen,test
        - --credentials=/etc/navchat/credentials.json
        - --token-key-file=/etc/navchat/token-key
        - --game-token-key-file=/etc/navchat/game-token-key  # verifies the coordinator's per-game tokens
        - --tls-cert=/etc/navchat/tls.crt
        - --tls-key=/etc/navchat/tls.key
        - --tls-client-ca=/etc/navchat/ca.crt
        - --score-ledger=/ledger  # shared by the replicas: once-a-run scores and run limits hold across them
        - --max-connection-age-seconds=300  # clients re-resolve, and reach replicas added since
        - --drain-seconds=10
        - --shutdown-grace-seconds=20
        ports:
        - {name: grpc, containerPort: 50051}
        - {name: health, containerPort: 8081}
        - {name: metrics, containerPort: 9464}
        # Kubernetes' own gRPC probes (1.24+) on the plaintext health port: they cannot speak TLS.
        startupProbe: {grpc: {port: 8081}, periodSeconds: 2, failureThreshold: 150}  # real data loads for a while
        readinessProbe: {grpc: {port: 8081}, periodSeconds: 5, failureThreshold: 1}
        livenessProbe: {grpc: {port: 8081}, periodSeconds: 10, failureThreshold: 6}
        resources:
          requests: {cpu: 500m, memory: 512Mi}
          limits: {memory: 2Gi}
        securityContext: {allowPrivilegeEscalation: false, readOnlyRootFilesystem: true, capabilities: {drop: [ALL]}}
        volumeMounts:
        - {name: secrets, mountPath: /etc/navchat, readOnly: true}
        - {name: ledger, mountPath: /ledger}
      volumes:
      - name: secrets
        secret: {secretName: navchat-sim, defaultMode: 0440}
      - name: ledger
        persistentVolumeClaim: {claimName: navchat-ledger}
---
apiVersion: v1
kind: Service
metadata:
  name: navchat-sim
  labels: {app.kubernetes.io/name: navchat-sim, app.kubernetes.io/part-of: navchat}
spec:
  clusterIP: None  # headless: DNS answers every ready pod's address
  selector: {app.kubernetes.io/name: navchat-sim}
  ports:
  - {name: grpc, port: 50051}
  - {name: metrics, port: 9464}
---
apiVersion: policy/v1
kind: PodDisruptionBudget
metadata:
  name: navchat-sim
spec:
  minAvailable: 2  # a node drain takes one replica at a time
  selector:
    matchLabels: {app.kubernetes.io/name: navchat-sim}
