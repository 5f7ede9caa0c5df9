# Voluntary disruptions (node drains, cluster upgrades) keep at least one weldvision pod
# serving; an evicted pod still drains its streams (deployment.yaml's preStop hook).
apiVersion: policy/v1
kind: PodDisruptionBudget
metadata:
  name: weldvision
  labels:
    app.kubernetes.io/name: weldvision
    app.kubernetes.io/component: server
spec:
  minAvailable: 1
  selector:
    matchLabels:
      app.kubernetes.io/name: weldvision
      app.kubernetes.io/component: server
