"""`posehmm reproduce` with the baselines in the tables, and subset scoring of reconstructions."""

from __future__ import annotations

import json

import numpy as np
import pytest

from posehmm.errors import InvalidValueError


class _MeanFill:
    """A model whose reconstruction fills hidden entries with the observed column mean (no JAX)."""

    def reconstruct(self, x, observed):
        x = np.asarray(x, np.float64)
        obs = np.asarray(observed, bool)
        col = np.where(obs, x, 0.0).sum(0) / np.maximum(obs.sum(0), 1)
        return np.where(obs, x, col + 0.1 * np.arange(x.shape[0])[:, None] % 3)


def test_subset_scores_equal_scoring_the_subset_alone():
    from posehmm.experiments.protocol import evaluate_reconstruction

    rng = np.random.default_rng(0)
    seqs = [rng.standard_normal((20, 5)) + i for i in range(5)]
    full = evaluate_reconstruction(_MeanFill(), seqs, [1, 3], subsets={"a": [0, 3], "b": [1, 2, 4], "empty": []})
    assert set(full["subsets"]) == {"a", "b"}
    for name, idx in (("a", [0, 3]), ("b", [1, 2, 4])):
        alone = evaluate_reconstruction(_MeanFill(), [seqs[i] for i in idx], [1, 3])
        for key in ("pcc", "mse", "pcc_std", "mse_std", "num_hidden_entries"):
            assert full["subsets"][name][key] == pytest.approx(alone[key], rel=1e-12), (name, key)
    with pytest.raises(InvalidValueError, match="subset 'bad'.*outside 0..4"):
        evaluate_reconstruction(_MeanFill(), seqs, [1], subsets={"bad": [5]})


def test_baseline_options_and_seeds_are_validated():
    from posehmm.experiments.reproduce import ReproduceConfig

    with pytest.raises(InvalidValueError, match="unknown argument.*bogus"):
        ReproduceConfig(baseline_options={"erd": {"bogus": 1}}).validate()
    with pytest.raises(InvalidValueError, match="unknown baseline 'tsbn'"):
        ReproduceConfig(baseline_options={"tsbn": {}}).validate()
    with pytest.raises(InvalidValueError, match="baseline_seeds"):
        ReproduceConfig(baseline_seeds=0).validate()
    ReproduceConfig(baseline_options={"erd": {"num_steps": 5}}).validate()
    assert {"crbm", "erd", "gpdm"} <= set(ReproduceConfig().methods)


@pytest.mark.slow
def test_reproduce_puts_baseline_rows_in_every_table(data_root, tmp_path):
    from posehmm.experiments.reproduce import ReproduceConfig, reproduce

    cfg = ReproduceConfig(states=(3,), table_states=3, seeds=(0, 1), methods=("crbm",), sweep_methods=(),
                          actions=("running",), num_generated=4, animate=False, baseline_seeds=1,
                          baseline_options={"crbm": {"num_epochs": 3, "num_hidden": 8}})
    res = reproduce(data_root, tmp_path, cfg, log=lambda s: None)
    act = res["actions"]["running"]
    assert [(r["method"], r["seed"]) for r in act["runs"]] == [("crbm", 0)]  # baseline_seeds=1 of (0, 1)
    saved = json.loads((tmp_path / "results.json").read_text())
    entry = saved["actions"]["running"]["table"]["crbm"]
    assert entry["pcc"][1] is None  # one seed: no spread, and the table shows none
    md = (tmp_path / "tables.md").read_text()
    assert f"| running | {entry['pcc'][0]:.4f} |" in md and f"| running | {entry['mse'][0]:.4f} |" in md
    assert f"{entry['ssim_vs_generated'][0]:.4f}" in md
    assert "TSBN (paper)" in md and "0.6735" in md  # the paper's TSBN running PCC, a method we lack
    assert "CRBM (paper)" in md and "0.8295" in md  # the paper's CRBM running SSIM
    # Table 1b splits the same windows into same- and cross-subject ones (09_07 is subject 9).
    n_cross = act["num_cross_subject"]
    assert 0 < n_cross < act["num_test"]
    same, cross = entry["same_subject_pcc"][0], entry["cross_subject_pcc"][0]
    line_same = f"| running (same-subject) | {act['num_test'] - n_cross} | {same:.4f} / {entry['same_subject_mse'][0]:.4f} |"
    line_cross = f"| running (cross-subject) | {n_cross} | {cross:.4f} / {entry['cross_subject_mse'][0]:.4f} |"
    assert line_same in md and line_cross in md
    rows = (tmp_path / "table1_subjects.csv").read_text().splitlines()
    assert rows[0].startswith("action,test windows,CRBM PCC / MSE") and len(rows) == 3
