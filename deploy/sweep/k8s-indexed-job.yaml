# A turret sweep campaign as a Kubernetes Indexed Job: pod I of N runs slice I of the same campaign into
# a shared volume; then `turret sweep merge /campaign/shard-* --out /campaign/all` joins the slices.
#   kubectl apply -f deploy/sweep/k8s-indexed-job.yaml
apiVersion: batch/v1
kind: Job
metadata:
  name: turret-sweep
spec:
  completionMode: Indexed
  completions: 16
  parallelism: 16
  template:
    spec:
      restartPolicy: Never
      containers:
        - name: sweep
          image: turret-arc:latest   # an image with target/release/turret on PATH
          command: ["sh", "-c"]
          args:
            - exec turret sweep --count 10000 --seed 1 --jobs 4 --no-plots
                --shard "$JOB_COMPLETION_INDEX/16" --out "/campaign/shard-$JOB_COMPLETION_INDEX"
          resources:
            requests: { cpu: "4" }
          volumeMounts:
            - { name: campaign, mountPath: /campaign }
      volumes:
        - name: campaign
          persistentVolumeClaim: { claimName: turret-campaign }
