# POE-KNN: the acoustic feature vector (504 values, all six mics) -> the nearest training sample's cloud.
# poe-train --config configs/poe_knn.yaml
name: poe_knn
model: poe_knn
knn:
  k: 1
  metric: euclidean
  standardize: true
train:
  val_fraction: 0.1
  seed: 0
