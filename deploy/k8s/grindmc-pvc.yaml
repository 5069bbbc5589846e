# The volume the shard pods write and the merge reads (docs/overnight.md,
# "Kubernetes"): ReadWriteMany, since the shard pods run on many nodes at
# once. Size: about 0.5 GB per million variants of the basin mixer for the
# shards, as much again for the merged results, and the merge's temporary
# copy of the largest file: 32 shards of a million variants need about
# 40 GiB; the request below leaves room for two such studies.
apiVersion: v1
kind: PersistentVolumeClaim
metadata:
  name: grindmc-results
spec:
  accessModes: [ReadWriteMany]
  resources:
    requests:
      storage: 100Gi
