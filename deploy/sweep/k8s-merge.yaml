# Written by `turret sweep submit --k8s`: joins the 16 shards of job turret-sweep into /campaign/merged of the claim turret-campaign.
# Apply once `kubectl wait --for=condition=complete job/turret-sweep` returned.
apiVersion: batch/v1
kind: Job
metadata:
  name: "turret-sweep-merge"
spec:
  backoffLimit: 0
  template:
    spec:
      restartPolicy: Never
      containers:
        - name: merge
          image: "turret-arc:0.1.0"
          command: ["/usr/local/bin/turret"]
          args: ["sweep", "merge", "--out", "/campaign/merged", "--plots", "/campaign/shards/shard-0", "/campaign/shards/shard-1", "/campaign/shards/shard-2", "/campaign/shards/shard-3", "/campaign/shards/shard-4", "/campaign/shards/shard-5", "/campaign/shards/shard-6", "/campaign/shards/shard-7", "/campaign/shards/shard-8", "/campaign/shards/shard-9", "/campaign/shards/shard-10", "/campaign/shards/shard-11", "/campaign/shards/shard-12", "/campaign/shards/shard-13", "/campaign/shards/shard-14", "/campaign/shards/shard-15"]
          volumeMounts:
            - { name: campaign, mountPath: /campaign }
            - { name: spec, mountPath: /spec, readOnly: true }
      volumes:
        - name: campaign
          persistentVolumeClaim: { claimName: "turret-campaign" }
        - name: spec
          configMap: { name: "turret-sweep-campaign" }
