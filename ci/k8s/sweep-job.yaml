# A Kubernetes indexed Job: one pod per shard (JOB_COMPLETION_INDEX, 0-based, with the shard
# count in QUADPULLEY_SHARDS, which must equal `completions`), each writing its shard folder to
# a shared volume. Then merge: kubectl wait --for=condition=complete job/quadpulley-sweep &&
# kubectl apply -f merge-job.yaml. The image is yours: one with quadpulley installed
# (`cargo install --locked --path .`) and the worlds at /worlds.
apiVersion: batch/v1
kind: Job
metadata:
  name: quadpulley-sweep
spec:
  completionMode: Indexed
  completions: 4
  parallelism: 4
  backoffLimit: 4
  template:
    spec:
      restartPolicy: Never
      containers:
        - name: sweep
          image: quadpulley:latest
          env:
            - name: QUADPULLEY_SHARDS
              value: "4"
            - name: QUADPULLEY_SWEEP
              value: /worlds/sweeps/paper-figures.toml
            - name: QUADPULLEY_RESULTS
              value: /results
          command: ["sh", "-c"]
          # exit 1 (this shard's gate) is left to the merge; a preempted pod resumes its shard
          args:
            - quadpulley sweep "$QUADPULLEY_SWEEP" --shard-from-env --out "$QUADPULLEY_RESULTS/shard-$JOB_COMPLETION_INDEX" || [ $? -eq 1 ]
          volumeMounts:
            - name: results
              mountPath: /results
      volumes:
        - name: results
          persistentVolumeClaim:
            claimName: quadpulley-results
