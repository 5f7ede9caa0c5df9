# kubectl apply -k docker/k8s   (the Secret `weldvision` is not here: see secret.example.yaml)
apiVersion: kustomize.config.k8s.io/v1beta1
kind: Kustomization
resources:
  - deployment.yaml
  - service.yaml
  - hpa.yaml
  - pdb.yaml
images:
  # The image docker/Dockerfile builds; set newName to where you pushed it.
  - name: weldvision
    newName: weldvision
    newTag: "0.1.0"
