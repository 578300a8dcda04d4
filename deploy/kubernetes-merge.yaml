# The one merge after deploy/kubernetes-job.yaml has completed: the shards' results on the
# shared claim into /results/merged (results.jsonl, report.md, report.html) and the verdict
# in the pod's log. Exit 1 names missing runs and the shards to rerun; nothing is written.
#   kubectl wait --for=condition=complete job/parallax-eval --timeout=2h
#   kubectl apply -f deploy/kubernetes-merge.yaml && kubectl logs -f job/parallax-merge
apiVersion: batch/v1
kind: Job
metadata:
  name: parallax-merge
spec:
  backoffLimit: 0
  template:
    spec:
      restartPolicy: Never
      containers:
        - name: merge
          image: registry.example.com/parallax:0.1.0   # the same image as the shards'
          workingDir: /parallax
          args: ["eval", "merge", "/results", "--out", "/results/merged", "--plan", "plans/example.toml"]
          resources:
            requests: { cpu: "2", memory: 2Gi }
            limits: { cpu: "2", memory: 4Gi }
          volumeMounts:
            - { name: results, mountPath: /results }
      volumes:
        - name: results
          persistentVolumeClaim:
            claimName: parallax-results
