# Position-KNN: the two servo encoder positions -> the observed cloud of the nearest training sample.
# poe-train --config configs/position_knn.yaml
name: position_knn
model: position_knn
knn:
  k: 1
  metric: euclidean
  standardize: true
train:
  val_fraction: 0.1
  seed: 0
