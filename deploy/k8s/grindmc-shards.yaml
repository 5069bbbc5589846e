# One shard of a grindmc study per pod (docs/overnight.md, "Shards on a cluster"):
# JOB_COMPLETION_INDEX is set by Kubernetes; completions is the shard count.
apiVersion: batch/v1
kind: Job
metadata:
  name: basin-mixer
spec:
  completionMode: Indexed
  completions: 32
  parallelism: 32
  backoffLimit: 64            # a retried pod resumes its shard from its last batch
  template:
    spec:
      restartPolicy: OnFailure
      containers:
      - name: grindmc
        image: registry.example/grindmc:0.1
        command: ["sh", "-c", "grindmc run studies/basin-mixer.toml --variants 1000000 --shard $JOB_COMPLETION_INDEX/32 --out /data/shards/basin-mixer/$JOB_COMPLETION_INDEX"]
        resources:
          requests: {cpu: "8", memory: 2Gi}
        volumeMounts: [{name: data, mountPath: /data}]
      volumes: [{name: data, persistentVolumeClaim: {claimName: grindmc-results}}]
