# Scales weldvision on CPU: 70 % of the pod's request (1500m, deployment.yaml), i.e. about
# 1.05 cores of measuring per pod before another is added.
apiVersion: autoscaling/v2
kind: HorizontalPodAutoscaler
metadata:
  name: weldvision
  labels:
    app.kubernetes.io/name: weldvision
    app.kubernetes.io/component: server
spec:
  scaleTargetRef:
    apiVersion: apps/v1
    kind: Deployment
    name: weldvision
  minReplicas: 2
  maxReplicas: 10
  metrics:
    - type: Resource
      resource:
        name: cpu
        target:
          type: Utilization
          averageUtilization: 70
  behavior:
    scaleUp:
      stabilizationWindowSeconds: 0
      policies:
        - type: Pods
          value: 2
          periodSeconds: 60
    # A stream holds its pod: CPU drops between welds and comes back with the next one, so
    # scaling down waits 10 minutes of low load and then removes one pod at a time, every 5
    # minutes. A removed pod drains its streams first (deployment.yaml's preStop hook).
    scaleDown:
      stabilizationWindowSeconds: 600
      selectPolicy: Min
      policies:
        - type: Pods
          value: 1
          periodSeconds: 300
