# The guide agent (scripted: no checkpoint), behind a headless Service.
apiVersion: apps/v1
kind: Deployment
metadata:
  name: navchat-guide
  labels: {app.kubernetes.io/name: navchat-guide, app.kubernetes.io/part-of: navchat}
spec:
  replicas: 1
  selector:
    matchLabels: {app.kubernetes.io/name: navchat-guide}
  template:
    metadata:
      labels: {app.kubernetes.io/name: navchat-guide, app.kubernetes.io/part-of: navchat}
      annotations: {prometheus.io/scrape: "true", prometheus.io/port: "9464"}
    spec:
      terminationGracePeriodSeconds: 40
      securityContext: {runAsNonRoot: true, runAsUser: 10001, runAsGroup: 10001, fsGroup: 10001, seccompProfile: {type: RuntimeDefault}}
      containers:
      - name: guide
        image: navchat
        imagePullPolicy: IfNotPresent
        command:
        - navchat-guide
        - --address=0.0.0.0:50053
        - --health-address=0.0.0.0:8081
        - --metrics-address=0.0.0.0:9464
        - --sim=dns:///navchat-sim:50051
        - --sim-tls-ca=/etc/navchat/ca.crt
        - --sim-tls-client-cert=/etc/navchat/tls.crt
        - --sim-tls-client-key=/etc/navchat/tls.key
        - --data=/opt/navchat/world
        - --policy=scripted  # or learned:/ckpt/speaker with navchat-checkpoints mounted at /ckpt
        - --token-file=/etc/navchat/guide.token
        - --credentials=/etc/navchat/callers.json
        - --tls-cert=/etc/navchat/tls.crt
        - --tls-key=/etc/navchat/tls.key
        - --tls-client-ca=/etc/navchat/ca.crt
        - --drain-seconds=10
        - --shutdown-grace-seconds=20
        ports:
        - {name: grpc, containerPort: 50053}
        - {name: health, containerPort: 8081}
        - {name: metrics, containerPort: 9464}
        startupProbe: {grpc: {port: 8081}, periodSeconds: 2, failureThreshold: 60}
        readinessProbe: {grpc: {port: 8081}, periodSeconds: 5, failureThreshold: 1}
        livenessProbe: {grpc: {port: 8081}, periodSeconds: 10, failureThreshold: 6}
        resources:
          requests: {cpu: 500m, memory: 512Mi}
          limits: {memory: 2Gi}
        securityContext: {allowPrivilegeEscalation: false, readOnlyRootFilesystem: true, capabilities: {drop: [ALL]}}
        volumeMounts:
        - {name: secrets, mountPath: /etc/navchat, readOnly: true}
        - {name: tmp, mountPath: /tmp}
      volumes:
      - name: secrets
        secret: {secretName: navchat-guide, defaultMode: 0440}
      - name: tmp
        emptyDir: {}
---
apiVersion: v1
kind: Service
metadata:
  name: navchat-guide
  labels: {app.kubernetes.io/name: navchat-guide, app.kubernetes.io/part-of: navchat}
spec:
  clusterIP: None
  selector: {app.kubernetes.io/name: navchat-guide}
  ports:
  - {name: grpc, port: 50053}
  - {name: metrics, port: 9464}
