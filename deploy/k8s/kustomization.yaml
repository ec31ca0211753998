# kubectl apply -k deploy/k8s   (after creating the grasp-token secret; see deploy/README.md)
# To run an image from your registry: kustomize edit set image grasp=REGISTRY/grasp:TAG
apiVersion: kustomize.config.k8s.io/v1beta1
kind: Kustomization
namespace: grasp
resources:
  - namespace.yaml
  - configmap.yaml
  - worker.yaml
  - coordinator.yaml
