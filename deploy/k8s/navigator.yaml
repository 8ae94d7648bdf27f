# The navigator agent: a Deployment the HorizontalPodAutoscaler sizes (so no replicas: here; apply
# would reset them), behind a headless Service.
apiVersion: apps/v1
kind: Deployment
metadata:
  name: navchat-navigator
  labels: {app.kubernetes.io/name: navchat-navigator, app.kubernetes.io/part-of: navchat}
spec:
  selector:
    matchLabels: {app.kubernetes.io/name: navchat-navigator}
  template:
    metadata:
      labels: {app.kubernetes.io/name: navchat-navigator, app.kubernetes.io/part-of: navchat}
      annotations: {prometheus.io/scrape: "true", prometheus.io/port: "9464"}
    spec:
      terminationGracePeriodSeconds: 40
      securityContext: {runAsNonRoot: true, runAsUser: 10001, runAsGroup: 10001, fsGroup: 10001, seccompProfile: {type: RuntimeDefault}}
      containers:
      - name: navigator
        image: navchat
        imagePullPolicy: IfNotPresent
        command:
        - navchat-navigator
        - --address=0.0.0.0:50052
        - --health-address=0.0.0.0:8081
        - --metrics-address=0.0.0.0:9464
        - --sim=dns:///navchat-sim:50051
        - --sim-tls-ca=/etc/navchat/ca.crt
        - --sim-tls-client-cert=/etc/navchat/tls.crt
        - --sim-tls-client-key=/etc/navchat/tls.key
        - --data=/opt/navchat/world
        # The teacher (an oracle baseline: the oracle credential, no hidden split) runs with no checkpoint.
        # A trained navigator: --policy=learned:/ckpt/nav with navchat-checkpoints mounted at /ckpt, no
        # --oracle-token-file and no oracle.token in Secret/navchat-navigator (least privilege:
        # docs/security.md; DeployManifestsTest fails a learned navigator that is given it).
        - --policy=teacher
        - --questioner=scripted
        - --oracle-token-file=/etc/navchat/oracle.token
        - --credentials=/etc/navchat/callers.json
        - --tls-cert=/etc/navchat/tls.crt
        - --tls-key=/etc/navchat/tls.key
        - --tls-client-ca=/etc/navchat/ca.crt
        - --max-connection-age-seconds=300  # clients re-resolve, and reach pods the HPA added
        - --drain-seconds=10
        - --shutdown-grace-seconds=20
        ports:
        - {name: grpc, containerPort: 50052}
        - {name: health, containerPort: 8081}
        - {name: metrics, containerPort: 9464}
        startupProbe: {grpc: {port: 8081}, periodSeconds: 2, failureThreshold: 60}
        readinessProbe: {grpc: {port: 8081}, periodSeconds: 5, failureThreshold: 1}
        livenessProbe: {grpc: {port: 8081}, periodSeconds: 10, failureThreshold: 6}
        resources:
          requests: {cpu: "1", memory: 1Gi}
          limits: {memory: 4Gi}
        securityContext: {allowPrivilegeEscalation: false, readOnlyRootFilesystem: true, capabilities: {drop: [ALL]}}
        volumeMounts:
        - {name: secrets, mountPath: /etc/navchat, readOnly: true}
        - {name: tmp, mountPath: /tmp}
      volumes:
      - name: secrets
        secret: {secretName: navchat-navigator, defaultMode: 0440}
      - name: tmp
        emptyDir: {}
---
apiVersion: v1
kind: Service
metadata:
  name: navchat-navigator
  labels: {app.kubernetes.io/name: navchat-navigator, app.kubernetes.io/part-of: navchat}
spec:
  clusterIP: None
  selector: {app.kubernetes.io/name: navchat-navigator}
  ports:
  - {name: grpc, port: 50052}
  - {name: metrics, port: 9464}
---
apiVersion: autoscaling/v2
kind: HorizontalPodAutoscaler
metadata:
  name: navchat-navigator
spec:
  scaleTargetRef: {apiVersion: apps/v1, kind: Deployment, name: navchat-navigator}
  minReplicas: 2
  maxReplicas: 8
  metrics:
  - type: Resource
    resource:
      name: cpu
      target: {type: Utilization, averageUtilization: 70}
---
apiVersion: policy/v1
kind: PodDisruptionBudget
metadata:
  name: navchat-navigator
spec:
  maxUnavailable: 1
  selector:
    matchLabels: {app.kubernetes.io/name: navchat-navigator}
