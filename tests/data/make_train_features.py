"""Make ``train_features.npz``: 600 labelled candidate features (paper preset: 9 features) from the training splits.

Golden data for tests/test_model.py (the runtime SVM decision function must
equal scikit-learn's on real training features).  Needs ../shared/data.

Usage::

    python tests/data/make_train_features.py
"""

from pathlib import Path

import numpy as np

from textloc.config import Config
from textloc.datasets import read_dataset
from textloc.training import collect

HERE = Path(__file__).resolve().parent
DATA = HERE.parents[2] / "shared" / "data"


def main():
    samples = read_dataset(DATA / "msra-td500" / "train")[:60] + read_dataset(DATA / "au-mstr-latin" / "train")[:40]
    ts = collect(samples, Config.paper(max_side=640), backend="reference", show_progress=False)
    rng = np.random.default_rng(0)
    pos, neg = np.flatnonzero(ts.y == 1), np.flatnonzero(ts.y == 0)
    idx = np.sort(np.r_[rng.choice(pos, 300, replace=False), rng.choice(neg, 300, replace=False)])
    np.savez_compressed(HERE / "train_features.npz", X=ts.X[idx], y=ts.y[idx])
    print(f"wrote {len(idx)} rows to {HERE / 'train_features.npz'}")


if __name__ == "__main__":
    main()
