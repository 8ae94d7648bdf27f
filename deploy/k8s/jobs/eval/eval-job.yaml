# An Indexed Job: pod I of N plays `navchat eval --shard I/N` (a fixed share of the split's episodes)
# through the coordinator and writes /results/shard-I on the shared volume. --resume: a pod restarted
# after a failure keeps its finished games. jobs/merge joins the shards once this Job is complete.
# N is written three times: completions, parallelism and SHARDS (manifests_test.py checks they agree).
apiVersion: batch/v1
kind: Job
metadata:
  name: navchat-eval
  labels: {app.kubernetes.io/name: navchat-eval, app.kubernetes.io/part-of: navchat}
spec:
  completionMode: Indexed
  completions: 4
  parallelism: 4
  backoffLimit: 8
  template:
    metadata:
      labels: {app.kubernetes.io/name: navchat-eval, app.kubernetes.io/part-of: navchat}
    spec:
      restartPolicy: OnFailure
      securityContext: {runAsNonRoot: true, runAsUser: 10001, runAsGroup: 10001, fsGroup: 10001, seccompProfile: {type: RuntimeDefault}}
      containers:
      - name: eval
        image: navchat
        imagePullPolicy: IfNotPresent
        env:
        # Declared, so that $(JOB_COMPLETION_INDEX) in the command is expanded from it.
        - name: JOB_COMPLETION_INDEX
          valueFrom:
            fieldRef: {fieldPath: "metadata.annotations['batch.kubernetes.io/job-completion-index']"}
        - {name: SHARDS, value: "4"}
        command:
        - navchat
        - eval
        - --coordinator=dns:///navchat-coordinator:50054
        - --tls-ca=/etc/navchat/ca.crt
        - --tls-client-cert=/etc/navchat/tls.crt
        - --tls-client-key=/etc/navchat/tls.key
        - --token-file=/etc/navchat/evaluator.token
        - --split=val_unseen
        - --history=target,last-qa,all
        - --branches=3
        - --parallel=4
        - --shard=$(JOB_COMPLETION_INDEX)/$(SHARDS)
        - --out=/results/shard-$(JOB_COMPLETION_INDEX)
        - --resume
        - --quiet
        resources:
          requests: {cpu: 250m, memory: 256Mi}
          limits: {memory: 1Gi}
        securityContext: {allowPrivilegeEscalation: false, readOnlyRootFilesystem: true, capabilities: {drop: [ALL]}}
        volumeMounts:
        - {name: secrets, mountPath: /etc/navchat, readOnly: true}
        - {name: results, mountPath: /results}
        - {name: tmp, mountPath: /tmp}
      volumes:
      - name: secrets
        secret: {secretName: navchat-eval, defaultMode: 0440}
      - name: results
        persistentVolumeClaim: {claimName: navchat-results}
      - name: tmp
        emptyDir: {}
