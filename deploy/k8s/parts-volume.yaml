# The volume the shards write their parts to and the merge reads: every pod mounts it, so it
# must be ReadWriteMany (NFS, CephFS, a cloud file store). Size it for N parts: a tile part
# is about one image, a sample part about 3 images (f64 sums).
apiVersion: v1
kind: PersistentVolumeClaim
metadata:
  name: rtx-parts
spec:
  accessModes: ["ReadWriteMany"]
  resources:
    requests:
      storage: 10Gi
