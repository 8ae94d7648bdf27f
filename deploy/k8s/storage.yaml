# Shared volumes. ReadWriteMany (NFS, CephFS, a cloud file store) lets pods on different nodes share them;
# on a one-node cluster ReadWriteOnce does as well.
apiVersion: v1
kind: PersistentVolumeClaim
metadata:
  name: navchat-results  # the evaluation's shards and their merge (jobs/eval, jobs/merge)
spec:
  accessModes: [ReadWriteMany]
  resources:
    requests:
      storage: 10Gi
---
apiVersion: v1
kind: PersistentVolumeClaim
metadata:
  name: navchat-checkpoints  # pretrained navigator and speaker in, RMM checkpoints out (jobs/train)
spec:
  accessModes: [ReadWriteMany]
  resources:
    requests:
      storage: 10Gi
---
apiVersion: v1
kind: PersistentVolumeClaim
metadata:
  name: navchat-ledger  # the simulator replicas' score ledger (--score-ledger): small, shared
spec:
  accessModes: [ReadWriteMany]
  resources:
    requests:
      storage: 1Gi
