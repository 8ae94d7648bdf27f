# Joins /results/shard-0 .. shard-(N-1) into /results/merged: games.jsonl, results_*.json and the
# rest, as one unsharded `navchat eval` would have written them. Files only: no servers, no secrets.
apiVersion: batch/v1
kind: Job
metadata:
  name: navchat-eval-merge
  labels: {app.kubernetes.io/name: navchat-eval-merge, app.kubernetes.io/part-of: navchat}
spec:
  backoffLimit: 2
  template:
    metadata:
      labels: {app.kubernetes.io/name: navchat-eval-merge, app.kubernetes.io/part-of: navchat}
    spec:
      restartPolicy: OnFailure
      securityContext: {runAsNonRoot: true, runAsUser: 10001, runAsGroup: 10001, fsGroup: 10001, seccompProfile: {type: RuntimeDefault}}
      containers:
      - name: merge
        image: navchat
        imagePullPolicy: IfNotPresent
        command:  # one folder a shard of jobs/eval (its completions)
        - navchat
        - eval
        - merge
        - --out=/results/merged
        - /results/shard-0
        - /results/shard-1
        - /results/shard-2
        - /results/shard-3
        resources:
          requests: {cpu: 100m, memory: 128Mi}
          limits: {memory: 1Gi}
        securityContext: {allowPrivilegeEscalation: false, readOnlyRootFilesystem: true, capabilities: {drop: [ALL]}}
        volumeMounts:
        - {name: results, mountPath: /results}
        - {name: tmp, mountPath: /tmp}
      volumes:
      - name: results
        persistentVolumeClaim: {claimName: navchat-results}
      - name: tmp
        emptyDir: {}
