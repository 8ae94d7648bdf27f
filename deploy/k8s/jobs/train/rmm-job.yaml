# `navchat-train rmm` on WORLD_SIZE ranks (torch c10d over Gloo): an Indexed Job whose index is the rank;
# rank 0 serves the rendezvous store, which the others reach through a headless Service selecting the
# rank-0 pod (its batch.kubernetes.io/job-completion-index label: Kubernetes 1.28+). Every rank reads the
# pretrained pair and shares --out (only rank 0 writes checkpoints) on navchat-checkpoints. A rank that
# fails stops the run (backoffLimit 0: the others would wait on it); apply the Job again to continue it
# from the last checkpoint (--resume). WORLD_SIZE must equal completions and parallelism, and divide --batch.
apiVersion: v1
kind: Service
metadata:
  name: navchat-rmm-master
  labels: {app.kubernetes.io/name: navchat-rmm, app.kubernetes.io/part-of: navchat}
spec:
  clusterIP: None
  publishNotReadyAddresses: true  # resolvable as soon as rank 0 has an address (no readiness probe to pass)
  selector:
    job-name: navchat-rmm
    batch.kubernetes.io/job-completion-index: "0"
  ports:
  - {name: store, port: 29500}
---
apiVersion: batch/v1
kind: Job
metadata:
  name: navchat-rmm
  labels: {app.kubernetes.io/name: navchat-rmm, app.kubernetes.io/part-of: navchat}
spec:
  completionMode: Indexed
  completions: 2
  parallelism: 2
  backoffLimit: 0
  template:
    metadata:
      labels: {app.kubernetes.io/name: navchat-rmm, app.kubernetes.io/part-of: navchat}
    spec:
      restartPolicy: Never
      securityContext: {runAsNonRoot: true, runAsUser: 10001, runAsGroup: 10001, fsGroup: 10001, seccompProfile: {type: RuntimeDefault}}
      containers:
      - name: rmm
        image: navchat
        imagePullPolicy: IfNotPresent
        env:
        - name: RANK
          valueFrom:
            fieldRef: {fieldPath: "metadata.annotations['batch.kubernetes.io/job-completion-index']"}
        - {name: WORLD_SIZE, value: "2"}
        - {name: MASTER_ADDR, value: navchat-rmm-master}
        - {name: MASTER_PORT, value: "29500"}
        - {name: GLOO_SOCKET_IFNAME, value: eth0}  # the pod network's interface
        command:
        - navchat-train
        - rmm
        - --data=/opt/navchat/world
        - --navigator=/ckpt/nav
        - --speaker=/ckpt/speaker
        - --branches=3
        - --batch=8
        - --out=/ckpt/rmm
        - --resume
        - --rank=$(RANK)
        - --world-size=$(WORLD_SIZE)
        - --master-addr=$(MASTER_ADDR)
        - --master-port=$(MASTER_PORT)
        ports:
        - {name: store, containerPort: 29500}
        resources:
          requests: {cpu: "2", memory: 2Gi}
          limits: {memory: 8Gi}
        securityContext: {allowPrivilegeEscalation: false, readOnlyRootFilesystem: true, capabilities: {drop: [ALL]}}
        volumeMounts:
        - {name: checkpoints, mountPath: /ckpt}
        - {name: tmp, mountPath: /tmp}
      volumes:
      - name: checkpoints
        persistentVolumeClaim: {claimName: navchat-checkpoints}
      - name: tmp
        emptyDir: {}
