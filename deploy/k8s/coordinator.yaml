# The coordinator: plays games between the agents for callers (navchat eval). A ClusterIP Service, the
# one entry point (kubectl port-forward, or make it a LoadBalancer).
apiVersion: apps/v1
kind: Deployment
metadata:
  name: navchat-coordinator
  labels: {app.kubernetes.io/name: navchat-coordinator, app.kubernetes.io/part-of: navchat}
spec:
  replicas: 1
  selector:
    matchLabels: {app.kubernetes.io/name: navchat-coordinator}
  template:
    metadata:
      labels: {app.kubernetes.io/name: navchat-coordinator, app.kubernetes.io/part-of: navchat}
      annotations: {prometheus.io/scrape: "true", prometheus.io/port: "9464"}
    spec:
      terminationGracePeriodSeconds: 40
      securityContext: {runAsNonRoot: true, runAsUser: 10001, runAsGroup: 10001, fsGroup: 10001, seccompProfile: {type: RuntimeDefault}}
      containers:
      - name: coordinator
        image: navchat
        imagePullPolicy: IfNotPresent
        command:
        - navchat-coordinator
        - --address=0.0.0.0:50054
        - --health-address=0.0.0.0:8081
        - --metrics-address=0.0.0.0:9464
        - --sim=dns:///navchat-sim:50051
        - --navigator=dns:///navchat-navigator:50052
        - --guide=dns:///navchat-guide:50053
        - --tls-ca=/etc/navchat/ca.crt
        - --tls-client-cert=/etc/navchat/tls.crt
        - --tls-client-key=/etc/navchat/tls.key
        - --navigator-token-file=/etc/navchat/navigator.token
        - --guide-name=guide
        - --credentials=/etc/navchat/callers.json
        - --game-token-key-file=/etc/navchat/game-token-key  # the navigators get per-game tokens
        - --tls-cert=/etc/navchat/tls.crt
        - --tls-key=/etc/navchat/tls.key
        - --tls-client-ca=/etc/navchat/ca.crt
        - --drain-seconds=10
        - --shutdown-grace-seconds=20
        ports:
        - {name: grpc, containerPort: 50054}
        - {name: health, containerPort: 8081}
        - {name: metrics, containerPort: 9464}
        readinessProbe: {grpc: {port: 8081}, periodSeconds: 5, failureThreshold: 1}
        livenessProbe: {grpc: {port: 8081}, initialDelaySeconds: 5, periodSeconds: 10, failureThreshold: 6}
        resources:
          requests: {cpu: 500m, memory: 256Mi}
          limits: {memory: 1Gi}
        securityContext: {allowPrivilegeEscalation: false, readOnlyRootFilesystem: true, capabilities: {drop: [ALL]}}
        volumeMounts:
        - {name: secrets, mountPath: /etc/navchat, readOnly: true}
      volumes:
      - name: secrets
        secret: {secretName: navchat-coordinator, defaultMode: 0440}
---
apiVersion: v1
kind: Service
metadata:
  name: navchat-coordinator
  labels: {app.kubernetes.io/name: navchat-coordinator, app.kubernetes.io/part-of: navchat}
spec:
  selector: {app.kubernetes.io/name: navchat-coordinator}
  ports:
  - {name: grpc, port: 50054}
  - {name: metrics, port: 9464}
