# Merges the shards of sweep-job.yaml into $QUADPULLEY_RESULTS/all (report.html, junit.xml);
# the Job fails when the gate fails.
apiVersion: batch/v1
kind: Job
metadata:
  name: quadpulley-merge
spec:
  backoffLimit: 0
  template:
    spec:
      restartPolicy: Never
      containers:
        - name: merge
          image: quadpulley:latest
          env:
            - name: QUADPULLEY_RESULTS
              value: /results
          command: ["sh", "-c"]
          args:
            - quadpulley merge "$QUADPULLEY_RESULTS"/shard-*/ --out "$QUADPULLEY_RESULTS/all"
          volumeMounts:
            - name: results
              mountPath: /results
      volumes:
        - name: results
          persistentVolumeClaim:
            claimName: quadpulley-results
