# The sharded evaluation: kubectl apply -k deploy/k8s/jobs/eval (after deploy/k8s or its secrets overlay).
namespace: navchat
resources:
- eval-job.yaml
images:
- name: navchat
  newName: navchat
  newTag: dev
