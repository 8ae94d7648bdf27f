# Data-parallel RMM training: kubectl apply -k deploy/k8s/jobs/train, once navchat-checkpoints holds
# the pretrained pair (docs/deploy.md).
namespace: navchat
resources:
- rmm-job.yaml
images:
- name: navchat
  newName: navchat
  newTag: dev
