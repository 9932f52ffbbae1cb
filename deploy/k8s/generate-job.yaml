# A Kubernetes Indexed Job: one pod per part; pod K generates the shards k with k % N == K.
# `--shard N` reads K from JOB_COMPLETION_INDEX, which Kubernetes sets in Indexed mode.
#
#   kubectl apply -f deploy/k8s/generate-job.yaml
#   # when all pods succeeded, on a machine that mounts the volume:
#   facetwin dataset merge --out /data/pengrui-100k /data/pengrui-100k.part-*
#
# A pod that is evicted restarts with the same index and `--resume` completes its part.
apiVersion: batch/v1
kind: Job
metadata:
  name: facetwin-generate
spec:
  completionMode: Indexed
  completions: 16          # N: the number of parts (keep equal to --shard below)
  parallelism: 16
  backoffLimitPerIndex: 3
  template:
    spec:
      restartPolicy: Never
      containers:
        - name: generate
          image: facetwin:latest   # deploy/image/Containerfile, built by deploy/image/build; push it and name it here
          command: ["/bin/sh", "-c"]
          args:
            - |
              set -e
              OUT=/data/pengrui-100k.part-$(printf %03d "$JOB_COMPLETION_INDEX")
              RESUME=""; [ -f "$OUT/manifest.json" ] && RESUME=--resume
              facetwin generate --samples 100000 --seed 0 --out "$OUT" --workers 4 --shard 16 $RESUME
              facetwin dataset verify "$OUT"
          env:
            - name: LP_NUM_THREADS
              value: "1"
          resources:
            requests: { cpu: "4", memory: 8Gi }
            limits: { cpu: "4", memory: 8Gi }
          volumeMounts:
            - { name: data, mountPath: /data }
      volumes:
        - name: data
          persistentVolumeClaim:
            claimName: facetwin-datasets
