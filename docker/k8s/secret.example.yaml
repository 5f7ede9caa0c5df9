# EXAMPLE ONLY - not applied by kustomization.yaml, and its values are placeholders.
# Make the real Secret from it (same name and keys), for example:
#
#   kubectl create secret generic weldvision \
#     --from-literal=database-url='postgres://weldvision:PASSWORD@postgres.example.svc:5432/weldvision' \
#     --from-literal=tokens="admin:$(openssl rand -hex 24):ops,write:$(openssl rand -hex 24):mes,read:$(openssl rand -hex 24):dashboard"
#
# database-url: ONE PostgreSQL that every replica shares (the binary's DATABASE_URL). The
#   connection is plain TCP, no TLS: keep the database on the cluster's network.
# tokens: the binary's WELDVISION_TOKENS, `role:token[:name]` entries separated by commas
#   (role read, write or admin, tokens at least 16 characters). Without tokens the binary refuses to
#   listen on 0.0.0.0.
apiVersion: v1
kind: Secret
metadata:
  name: weldvision
  labels:
    app.kubernetes.io/name: weldvision
  annotations:
    weldvision/example: "placeholders: replace every value before use"
type: Opaque
stringData:
  database-url: postgres://weldvision:CHANGE-ME@postgres:5432/weldvision
  tokens: admin:CHANGE-ME-to-openssl-rand-hex-24:ops
