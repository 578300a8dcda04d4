# A Parallax evaluation sharded over a Kubernetes Indexed Job: each pod runs
# `parallax eval` on its share (shard index of completions) and writes its own
# results-K-of-N.jsonl to the shared volume; afterwards, merge once with
# deploy/kubernetes-merge.yaml (parallax eval merge /results --out /results/merged --plan …).
# The image is deploy/Dockerfile's (the binary with the model built in, ONNX Runtime in its
# cache, the plans and scenes): pods need no network. The results volume is the
# ReadWriteMany claim defined below; adjust its storage class to the cluster's.
# Keep JOB_COMPLETIONS equal to `completions` (the shard count).
apiVersion: v1
kind: PersistentVolumeClaim
metadata:
  name: parallax-results
spec:
  # A ReadWriteMany class of the cluster's (nfs-client: the NFS subdir provisioner's).
  storageClassName: nfs-client
  accessModes: ["ReadWriteMany"]
  resources:
    requests:
      storage: 20Gi
---
apiVersion: batch/v1
kind: Job
metadata:
  name: parallax-eval
spec:
  completionMode: Indexed
  completions: 8
  parallelism: 8
  backoffLimit: 16            # a killed pod resumes: finished runs are not redone
  template:
    spec:
      restartPolicy: OnFailure
      containers:
        - name: eval
          image: registry.example.com/parallax:0.1.0   # built from deploy/Dockerfile
          workingDir: /parallax
          args: ["eval", "plans/example.toml", "--out", "/results"]
          env:
            # JOB_COMPLETION_INDEX is set by Kubernetes; the shard count is not, so pass it.
            - name: JOB_COMPLETIONS
              value: "8"
          resources:
            requests: { cpu: "2", memory: 2Gi }
            limits: { cpu: "2", memory: 4Gi }
          volumeMounts:
            - { name: results, mountPath: /results }
      volumes:
        - name: results
          persistentVolumeClaim:
            claimName: parallax-results   # ReadWriteMany
