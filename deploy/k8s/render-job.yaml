# A sharded render as a Kubernetes Indexed Job: pod K (JOB_COMPLETION_INDEX, set by
# Kubernetes for `completionMode: Indexed`) renders shard K/SHARDS into the shared volume
# `rtx-parts`; merge-job.yaml then writes the image. Keep `completions` equal to SHARDS.
#
#   kubectl apply -f deploy/k8s/parts-volume.yaml      # once: the shared volume
#   kubectl apply -f deploy/k8s/render-job.yaml
#   kubectl wait --for=condition=complete job/rtx-render --timeout=2h
#   kubectl apply -f deploy/k8s/merge-job.yaml
#
# The image is deploy/docker/Dockerfile's: rtxc, and the examples at /opt/rtx/examples,
# whose meshes come from ../../shared/scenes (the volume `rtx-scenes` at /opt/shared/scenes).
# A pod that fails is retried for its own index (backoffLimitPerIndex), and a rerun shard
# writes the same bytes, so retries never change the merged image.
apiVersion: batch/v1
kind: Job
metadata:
  name: rtx-render
  labels:
    app: rtx
spec:
  completionMode: Indexed
  completions: 8
  parallelism: 8
  backoffLimitPerIndex: 2
  template:
    metadata:
      labels:
        app: rtx
    spec:
      restartPolicy: Never
      containers:
        - name: render
          image: rtx:latest
          command: ["/bin/sh", "-c"]
          args:
            - exec rtxc render "$SCENE" --shard "$JOB_COMPLETION_INDEX/$SHARDS" -o "$PARTS/part-$JOB_COMPLETION_INDEX.exr" $RTX_ARGS
          env:
            - name: SHARDS
              value: "8"
            - name: SCENE
              value: /opt/rtx/examples/ao.toml
            - name: PARTS
              value: /parts
            # --threads as the CPUs requested below: a pod sees all of its node's cores.
            - name: RTX_ARGS
              value: --size 1024x768 --threads 4
          resources:
            requests:
              cpu: "4"
              memory: 2Gi
          volumeMounts:
            - name: parts
              mountPath: /parts
            - name: scenes
              mountPath: /opt/shared/scenes
              readOnly: true
      volumes:
        - name: parts
          persistentVolumeClaim:
            claimName: rtx-parts
        - name: scenes
          persistentVolumeClaim:
            claimName: rtx-scenes
            readOnly: true
