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
    with pytest.raises(InvalidValueError, match="unknown baseline 'bogus'"):
        ReproduceConfig(baseline_options={"bogus": {}}).validate()
    with pytest.raises(InvalidValueError, match="baseline_seeds"):
        ReproduceConfig(baseline_seeds=0).validate()
    ReproduceConfig(baseline_options={"erd": {"num_steps": 5}}).validate()
    assert {"crbm", "erd", "gpdm", "tsbn"} <= set(ReproduceConfig().methods)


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
    assert "CRBM (paper)" not in md and "[0.8295]" in md  # the paper's CRBM running SSIM beside ours
    # Table 1b splits the same windows into same- and cross-subject ones (09_07 is subject 9).
    n_cross = act["num_cross_subject"]
    assert 0 < n_cross < act["num_test"]
    same, cross = entry["same_subject_pcc"][0], entry["cross_subject_pcc"][0]
    line_same = f"| running (same-subject) | {act['num_test'] - n_cross} | {same:.4f} / {entry['same_subject_mse'][0]:.4f} |"
    line_cross = f"| running (cross-subject) | {n_cross} | {cross:.4f} / {entry['cross_subject_mse'][0]:.4f} |"
    assert line_same in md and line_cross in md
    rows = (tmp_path / "table1_subjects.csv").read_text().splitlines()
    assert rows[0].startswith("action,test windows,CRBM PCC / MSE") and len(rows) == 3


def test_fig1_shows_every_method_with_error_bars_in_vector_formats(tmp_path, monkeypatch):
    """Swept methods as curves with std error bars, other kinds at the table Q, baselines (no Q)
    as a line with a band; .svg and .pdf are vector, .png raster."""
    from posehmm.experiments.figures import fig1

    def cell(m, s):
        return (m, s)

    sweep = {"hmm": {str(q): {"pcc": 0.5 + q / 100, "pcc_std": 0.02, "mse": 1.0 - q / 100, "mse_std": 0.01,
                              "log_likelihood": -30.0 + q, "log_likelihood_std": 0.5, "num_seeds": 2}
                     for q in (3, 5, 10)}}
    table = {"hmm": {"pcc": cell(0.6, 0.02), "mse": cell(0.9, 0.01), "log_likelihood": cell(-20.0, 0.5)},
             "hhmm-a": {"pcc": cell(0.65, 0.03), "mse": cell(0.8, 0.02), "log_likelihood": cell(-21.0, 0.4)},
             "crbm": {"pcc": cell(0.4, 0.05), "mse": cell(1.2, 0.1)},
             "tsbn": {"pcc": cell(0.7, 0.01), "mse": cell(0.5, 0.02), "log_likelihood": cell(-25.0, 1.0)}}
    act = {"sweep": sweep, "table": table}
    import matplotlib.axes

    calls = []
    original = matplotlib.axes.Axes.errorbar

    def recording(self, x, y, yerr=None, **kw):
        calls.append((kw.get("label"), list(np.atleast_1d(x)), list(np.atleast_1d(yerr))))
        return original(self, x, y, yerr=yerr, **kw)

    monkeypatch.setattr(matplotlib.axes.Axes, "errorbar", recording)
    fig1(tmp_path / "fig.svg", "walking", act, 10)
    svg = (tmp_path / "fig.svg").read_text()
    assert svg.lstrip().startswith("<?xml") and "<svg" in svg
    for text in ("<!-- HHMM-A (Q = 10) -->", "<!-- CRBM (no Q) -->", "<!-- HMM -->", "walking: reconstruction PCC",
                 "<!-- TSBN (no Q, lower bound) -->"):
        assert text in svg, text
    # HMM: a curve over Q with its std as error bars in all three panels; HHMM-A: one point at Q = 10
    assert [c for c in calls if c[0] == "HMM"] == [("HMM", [3, 5, 10], [0.02] * 3), ("HMM", [3, 5, 10], [0.01] * 3),
                                                   ("HMM", [3, 5, 10], [0.5] * 3)]
    assert [c for c in calls if c[0] == "HHMM-A (Q = 10)"] == [("HHMM-A (Q = 10)", [10], [0.03]),
                                                               ("HHMM-A (Q = 10)", [10], [0.02]),
                                                               ("HHMM-A (Q = 10)", [10], [0.4])]
    assert not any(c[0].startswith("CRBM") for c in calls)          # a baseline is a line with a band
    fig1(tmp_path / "fig.pdf", "walking", act, 10)
    assert (tmp_path / "fig.pdf").read_bytes()[:4] == b"%PDF"
    fig1(tmp_path / "fig.png", "walking", act, 10)
    assert (tmp_path / "fig.png").read_bytes()[:4] == b"\x89PNG"
    from posehmm.errors import InvalidValueError
    from posehmm.experiments.reproduce import ReproduceConfig

    with pytest.raises(InvalidValueError, match="figure_format"):
        ReproduceConfig(figure_format="jpg").validate()


@pytest.mark.slow
def test_jobs_run_actions_in_parallel_with_the_same_numbers(data_root, tmp_path):
    from dataclasses import replace

    from posehmm.experiments.protocol import json_safe
    from posehmm.experiments.reproduce import ReproduceConfig, reproduce

    cfg = ReproduceConfig(states=(3,), table_states=3, seeds=(0,), methods=("hmm",), sweep_methods=("hmm",),
                          actions=("running", "boxing"), num_generated=4, animate=False, recommended=())
    one = reproduce(data_root, tmp_path / "one", cfg, log=lambda s: None)
    two = reproduce(data_root, tmp_path / "two", replace(cfg, jobs=2), log=lambda s: None)
    assert one["tables"] == two["tables"]
    for a in ("running", "boxing"):                    # every number equal (NaN as None), timings aside
        r1 = [json_safe({k: v for k, v in r.items() if k not in ("fit_seconds", "seconds")}) for r in one["actions"][a]["runs"]]
        r2 = [json_safe({k: v for k, v in r.items() if k not in ("fit_seconds", "seconds")}) for r in two["actions"][a]["runs"]]
        assert r1 == r2
        assert (tmp_path / "two" / f"fig1_{a}.png").is_file()
