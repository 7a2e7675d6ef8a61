"""Table I's KNN rows retrieve from the whole training split (fit and validation parts)."""

import numpy as np

from poe.config import load_config
from poe.data import PoeDataset, validation_split


def test_knn_lookup_table_is_the_whole_training_split(synthetic_dataset, tmp_path):
    from poe.experiments.table1 import _whole_training_split
    from poe.models.config import RunConfig
    from poe.models.knn import PositionKNN

    path, _ = synthetic_dataset
    with PoeDataset(path) as ds:
        train = np.asarray(ds.split["train"])
        fit, val = validation_split(train, 0.2, 0)
        assert len(val) > 0
        model = PositionKNN(load_config(RunConfig, "configs/position_knn.yaml"), ds.finger)
        model.fit(ds, fit)                                       # a run that stored the fit part only ...
        model = _whole_training_split(model, ds, "Position-KNN")
        np.testing.assert_array_equal(np.sort(model.train_indices), train)   # ... Table I retrieves from all of it
