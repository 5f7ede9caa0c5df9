# weldvision inside the cluster: port 80 to the container port named `http` (8080).
#
# WebSocket streams (/v1/stream, /v1/sessions/{id}/watch) are long-lived: whatever exposes this
# Service outside the cluster (an Ingress controller, a Gateway, a cloud load balancer) must pass
# the `Upgrade: websocket` / `Connection: Upgrade` headers through and have idle and read timeouts
# longer than a weld (many default to 60 s, which cuts a stream that pauses between seams).
# ingress-nginx, for example: nginx.ingress.kubernetes.io/proxy-read-timeout: "3600" and
# proxy-send-timeout: "3600".
#
# Sessions listed at GET /v1/sessions, their watch feeds and their Rerun recordings live in the
# replica that runs the stream; everything in the store (models, welds, images) is served by any.
apiVersion: v1
kind: Service
metadata:
  name: weldvision
  labels:
    app.kubernetes.io/name: weldvision
    app.kubernetes.io/component: server
spec:
  type: ClusterIP
  selector:
    app.kubernetes.io/name: weldvision
    app.kubernetes.io/component: server
  ports:
    - name: http
      port: 80
      targetPort: http
      protocol: TCP
