# Written by `turret sweep submit --k8s`: 10000 scenarios in 16 shards. Pod I runs shard I into the claim turret-campaign;
# a failed pod is retried and resumes its shard. Apply, wait, then apply merge.yaml:
#   kubectl apply -f campaign.yaml
#   kubectl wait --for=condition=complete --timeout=24h job/turret-sweep
#   kubectl apply -f merge.yaml
apiVersion: v1
kind: ConfigMap
metadata:
  name: "turret-sweep-campaign"
data:
  sweep.toml: |
    [campaign]
    count = 10000
    seed = 1
    duration_s = 30.0
    laws = ["arc", "arc-freeze", "lqr", "arc-sat"]
    worst = 10
    timing = "next-period"

    [outcome]
    settle_s = 20.0
    bound_rad = 0.5

    [draw]
    truth_rel_spread = 0.3
    uncertainty_amplitude_scale = [0.0, 10.0]
    uncertainty_freq_scale = [0.1, 10.0]
    road_amplitude_rad = [0.0, 0.3]
    road_freq_rad_s = [0.2, 5.0]
    theta_hat0_rad = [-10.0, 10.0]
    reference_kinds = ["constant", "smooth-step", "sine"]
    reference_rad = [-5.0, 10.0]
    smooth_step_duration_s = [0.5, 4.0]
    sine_amplitude_rad = [0.1, 1.0]
    sine_freq_rad_s = [0.1, 2.0]
    drop_state_prob = [0.0, 0.02]
    late_command_prob = [0.0, 0.02]
    stall_prob = [0.0, 0.001]
    stall_periods = [2, 20]
    angle_quantum_rad = [0.0, 0.0001]
    angle_noise_rad = [0.0, 0.0001]
    rate_noise_rad_s = [0.0, 0.001]
    um_limit_rel = [0.3, 3000.0]
    uc_limit_rel = [0.3, 3000.0]
    lambda_cap_per_s = [100.0, 400.0]
    gamma_scale = [0.1, 10.0]
    k1_scale = [0.1, 10.0]
    k2_scale = [0.1, 10.0]
---
apiVersion: batch/v1
kind: Job
metadata:
  name: "turret-sweep"
spec:
  completionMode: Indexed
  completions: 16
  parallelism: 16
  backoffLimit: 16
  template:
    spec:
      restartPolicy: Never
      containers:
        - name: shard
          image: "turret-arc:0.1.0"
          command: ["/usr/local/bin/turret"]
          args: ["sweep", "--config", "/spec/sweep.toml", "--jobs", "4", "--shard", "$(JOB_COMPLETION_INDEX)/16", "--no-plots", "--out", "/campaign/shards/shard-$(JOB_COMPLETION_INDEX)"]
          resources:
            requests: { cpu: "4" }
            limits: { cpu: "4" }
          volumeMounts:
            - { name: campaign, mountPath: /campaign }
            - { name: spec, mountPath: /spec, readOnly: true }
      volumes:
        - name: campaign
          persistentVolumeClaim: { claimName: "turret-campaign" }
        - name: spec
          configMap: { name: "turret-sweep-campaign" }
