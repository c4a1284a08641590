# Merges the parts of render-job.yaml into $PARTS/$OUTPUT once that Job is complete
# (`kubectl wait --for=condition=complete job/rtx-render`). rtxc merge names any shard that
# is missing or does not belong, and exits non-zero, so the Job fails visibly.
apiVersion: batch/v1
kind: Job
metadata:
  name: rtx-merge
  labels:
    app: rtx
spec:
  completions: 1
  backoffLimit: 0
  template:
    metadata:
      labels:
        app: rtx
    spec:
      restartPolicy: Never
      containers:
        - name: merge
          image: rtx:latest
          command: ["/bin/sh", "-c"]
          args:
            - k=0; set --; while [ "$k" -lt "$SHARDS" ]; do set -- "$@" "$PARTS/part-$k.exr"; k=$((k + 1)); done; exec rtxc merge "$@" -o "$PARTS/$OUTPUT"
          env:
            - name: SHARDS
              value: "8"
            - name: PARTS
              value: /parts
            - name: OUTPUT
              value: ao.exr
          volumeMounts:
            - name: parts
              mountPath: /parts
      volumes:
        - name: parts
          persistentVolumeClaim:
            claimName: rtx-parts
