# weldvision: the HTTP/WebSocket service, stateless per stream; every replica shares one
# PostgreSQL (models, revisions, weld records and, with --images-in-db, calibration images).
# Checked offline by tests/manifests (cargo test -p weldvision --test manifests): labels,
# probes, ports, every flag and env var against the real binary's `serve --help`, and a run
# of the binary with these arguments.
apiVersion: apps/v1
kind: Deployment
metadata:
  name: weldvision
  labels:
    app.kubernetes.io/name: weldvision
    app.kubernetes.io/component: server
spec:
  # No `replicas:` here: hpa.yaml owns the count (2-10); a fixed number would be reset on
  # every `kubectl apply`.
  revisionHistoryLimit: 5
  selector:
    matchLabels:
      app.kubernetes.io/name: weldvision
      app.kubernetes.io/component: server
  strategy:
    type: RollingUpdate
    rollingUpdate:
      # A new pod is ready before an old one starts draining: capacity never drops in a rollout.
      maxSurge: 1
      maxUnavailable: 0
  template:
    metadata:
      labels:
        app.kubernetes.io/name: weldvision
        app.kubernetes.io/component: server
    spec:
      # What the binary does on SIGTERM (service/server/src/cli/serve.rs, `shutdown_signal`): it
      # drains: /readyz answers 503 and new streams and writes are refused with 503 and
      # Retry-After, while the open stream sessions go on (each ends as its client ends it, with
      # its `summary` and its weld record judged), for at most --drain-seconds (840 below);
      # then, or once no stream is open, axum's graceful shutdown finishes the plain HTTP
      # requests in flight. The preStop hook below only sleeps 10 s, for the endpoints and load
      # balancers to drop the pod before SIGTERM; it does not wait for the streams (the binary
      # drains them itself, refusing new ones from the first moment). This grace period bounds
      # the sleep and the drain: set it (and --drain-seconds below it) above your longest weld;
      # a stream still open when it runs out is killed (its client sees a reset, its weld record
      # reads `interrupted` and can be continued on another pod with `append`).
      terminationGracePeriodSeconds: 900
      securityContext:
        # The Dockerfile's `weldvision` user.
        runAsNonRoot: true
        runAsUser: 10001
        runAsGroup: 10001
        fsGroup: 10001
        seccompProfile:
          type: RuntimeDefault
      containers:
        - name: weldvision
          # docker build -f docker/Dockerfile -t weldvision:0.1.0 . (compose builds the same
          # image); kustomization.yaml's `images:` points it at your registry.
          image: weldvision:0.1.0
          imagePullPolicy: IfNotPresent
          # The Dockerfile's ENTRYPOINT, spelled out so the arguments below are the whole command.
          command: ["weldvision"]
          args:
            - serve
            # All interfaces, the port the Dockerfile EXPOSEs. The binary refuses to listen
            # beyond loopback without API tokens: WELDVISION_TOKENS below gives them.
            - --addr=0.0.0.0:8080
            # Rerun recordings only (DATA/recordings): an emptyDir, lost with the pod. Models,
            # revisions, weld records and images are in PostgreSQL.
            - --data=/var/lib/weldvision
            # Calibration images in the database too, so any replica serves any model's images.
            - --images-in-db
            - --log-format=json
            - --drain-seconds=840
            # Recordings in the database too (with --images-in-db), and every pod's sessions
            # listed and watchable from any pod, over PostgreSQL's LISTEN/NOTIFY.
            # --rate-limit (default 50 requests/s per client address) counts the TCP peer
            # unless it is one of --trusted-proxies: behind an ingress add
            # --trusted-proxies=<the ingress pods' CIDR> so each client (from X-Forwarded-For)
            # has its own budget; --token-rate-limit (200/s) bounds each token whatever its
            # address.
          env:
            # The store: `postgres://USER:PASSWORD@HOST:5432/DB`, the SAME database for every
            # replica (SQLite would give each pod its own store in its emptyDir). Never logged.
            - name: DATABASE_URL
              valueFrom:
                secretKeyRef:
                  name: weldvision
                  key: database-url
            # API tokens, `role:token[:name]` separated by commas (role read, write or admin:
            # an MES that keeps weld records needs write, only deletes need admin).
            - name: WELDVISION_TOKENS
              valueFrom:
                secretKeyRef:
                  name: weldvision
                  key: tokens
          ports:
            - name: http
              containerPort: 8080
              protocol: TCP
          # /readyz asks the store to answer (503 `store_unavailable` when PostgreSQL does not);
          # /healthz only says the process serves. The port opens after the store is open and
          # migrated, so the startup probe allows for a slow first migration.
          startupProbe:
            httpGet:
              path: /healthz
              port: http
            periodSeconds: 2
            failureThreshold: 60
          readinessProbe:
            httpGet:
              path: /readyz
              port: http
            periodSeconds: 5
            timeoutSeconds: 3
            failureThreshold: 2
          livenessProbe:
            httpGet:
              path: /healthz
              port: http
            periodSeconds: 10
            timeoutSeconds: 3
            failureThreshold: 3
          lifecycle:
            preStop:
              exec:
                # 10 s for the endpoints and load balancers to stop sending to this pod; then
                # SIGTERM, and the binary drains (open streams go on to their stop).
                command: ["sleep", "10"]
          # sized in PERFORMANCE.md, "Sizing"
          # From the measured server CPU per frame (PERFORMANCE.md, "Sizing"): 1.5-1.7 ms per
          # 800x600 JPEG width frame, 2.5-2.7 ms with depth, 6.5-7.7 ms at 1528x1200.
          # 1500m is one stream sending as fast as it can (1.5 cores at about 1000 frames/s), or
          # about eight 100 frames/s width cameras at 800x600 (0.17 core each), five with depth
          # (0.27 core each), or two 1528x1200 width + depth cameras at 100 frames/s. Peak RSS was
          # 87-103 MiB for 1-4 streams at 800x600, 114-120 MiB at 1528x1200, 162 MiB with Rerun,
          # 163 MiB over a 10-minute soak with calibrations. The memory limit leaves room for one
          # large calibration upload; bodies up to --max-body-mb (256 MiB) are accepted, so
          # lower that flag or raise the limit if you upload sets that large.
          # No CPU limit on purpose: throttling adds latency to every frame; the request is what
          # the scheduler and the HPA (70 % of it) go by.
          resources:
            requests:
              cpu: "1500m"
              memory: "256Mi"
            limits:
              memory: "512Mi"
          securityContext:
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
            capabilities:
              drop: ["ALL"]
          volumeMounts:
            - name: data
              mountPath: /var/lib/weldvision
            - name: tmp
              mountPath: /tmp
      volumes:
        # The Dockerfile's VOLUME; Kubernetes ignores image volumes, so it is mounted here.
        # Rerun recordings (streams started with "rerun": true) grow at up to ~35 MB/s of
        # recorded stream and are kept 50 at a time (--rerun-keep): going over sizeLimit
        # evicts the pod and cuts its streams, so lower --rerun-keep rather than raise this.
        - name: data
          emptyDir:
            sizeLimit: 8Gi
        - name: tmp
          emptyDir:
            sizeLimit: 256Mi
