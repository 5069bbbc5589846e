# The merge, once every shard pod has succeeded
# (kubectl wait --for=condition=complete job/basin-mixer --timeout=24h,
# then kubectl apply -f deploy/k8s/grindmc-merge.yaml).
apiVersion: batch/v1
kind: Job
metadata:
  name: basin-mixer-merge
spec:
  backoffLimit: 4
  template:
    spec:
      restartPolicy: OnFailure
      containers:
      - name: grindmc
        image: registry.example/grindmc:0.1
        command: ["sh", "-c", "grindmc merge /data/results/basin-mixer /data/shards/basin-mixer/*"]
        resources:
          requests: {cpu: "4", memory: 8Gi}   # docs/overnight.md, "Sizing a run"
        volumeMounts: [{name: data, mountPath: /data}]
      volumes: [{name: data, persistentVolumeClaim: {claimName: grindmc-results}}]
