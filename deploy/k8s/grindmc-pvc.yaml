# The volume the shard pods write and the merge reads (docs/overnight.md,
# "Kubernetes"): ReadWriteMany, since the shard pods run on many nodes at
# once. Size (docs/overnight.md, "Sizing a run"): about 0.84 GB per million
# variants of the basin mixer for the shards and as much again for the
# merged results: 32 shards of a million variants need about 54 GB; the
# request below leaves room for two such studies.
apiVersion: v1
kind: PersistentVolumeClaim
metadata:
  name: grindmc-results
spec:
  accessModes: [ReadWriteMany]
  resources:
    requests:
      storage: 128Gi
