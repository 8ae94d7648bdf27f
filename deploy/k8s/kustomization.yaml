# navchat on Kubernetes: the simulator (3 replicas), navigator (autoscaled) and guide agents, the
# coordinator, their Secrets and the shared volumes. Jobs (sharded evaluation, its merge, RMM training)
# are in jobs/*, applied one by one. docs/deploy.md says how.
#   kubectl kustomize deploy/k8s          # render
#   deploy/k8s/make-secrets.sh OUT && kubectl apply -k OUT    # with real secrets (an overlay of this)
namespace: navchat
resources:
- namespace.yaml
- storage.yaml
- simulator.yaml
- navigator.yaml
- guide.yaml
- coordinator.yaml
images:
- name: navchat
  newName: navchat  # your registry's name for deploy/container/Dockerfile's image
  newTag: dev
# Fixed Secret names: the Jobs' kustomizations refer to them, and make-secrets.sh's overlay replaces them.
# After changing a Secret, `kubectl -n navchat rollout restart deployment` picks it up.
generatorOptions:
  disableNameSuffixHash: true
# Placeholders only (short, not JSON, not PEM: every server refuses to start on them). Real ones:
# deploy/k8s/make-secrets.sh OUT writes them and an overlay that replaces these.
secretGenerator:
- name: navchat-sim
  literals:
  - credentials.json=PLACEHOLDER
  - token-key=PLACEHOLDER
  - game-token-key=PLACEHOLDER
  - tls.crt=PLACEHOLDER
  - tls.key=PLACEHOLDER
  - ca.crt=PLACEHOLDER
- name: navchat-navigator
  literals:
  - callers.json=PLACEHOLDER
  - oracle.token=PLACEHOLDER
  - tls.crt=PLACEHOLDER
  - tls.key=PLACEHOLDER
  - ca.crt=PLACEHOLDER
- name: navchat-guide
  literals:
  - callers.json=PLACEHOLDER
  - guide.token=PLACEHOLDER
  - tls.crt=PLACEHOLDER
  - tls.key=PLACEHOLDER
  - ca.crt=PLACEHOLDER
- name: navchat-coordinator
  literals:
  - callers.json=PLACEHOLDER
  - navigator.token=PLACEHOLDER
  - game-token-key=PLACEHOLDER
  - tls.crt=PLACEHOLDER
  - tls.key=PLACEHOLDER
  - ca.crt=PLACEHOLDER
- name: navchat-eval
  literals:
  - evaluator.token=PLACEHOLDER
  - tls.crt=PLACEHOLDER
  - tls.key=PLACEHOLDER
  - ca.crt=PLACEHOLDER
