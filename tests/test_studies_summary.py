"""cimloc.studies.summary: means over trials."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from cimloc.studies.summary import summarize


def test_summarize_means_over_trials():
    df = pd.DataFrame(
        {
            "cell_id": list("abcd"),
            "kind": "k",
            "scene": "s",
            "mode": "local",
            "trial": [0, 1, 0, 1],
            "seed": 1,
            "trial_seed": 1,
            "bits": ["2", "2", "fp", "fp"],
            "rmse_m": [1.0, 3.0, 0.5, 0.7],
        }
    )
    t = summarize(df, ["bits"])
    assert t["rmse_m"].tolist() == [2.0, 0.6]
    assert t["n"].tolist() == [2, 2]
    assert t["rmse_m_std"].iloc[0] == pytest.approx(np.sqrt(2.0))
