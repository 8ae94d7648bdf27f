# The merge of the evaluation's shards, a second Job: apply it once jobs/eval is complete.
#   kubectl -n navchat wait --for=condition=complete job/navchat-eval --timeout=24h
#   kubectl apply -k deploy/k8s/jobs/merge
namespace: navchat
resources:
- merge-job.yaml
images:
- name: navchat
  newName: navchat
  newTag: dev
