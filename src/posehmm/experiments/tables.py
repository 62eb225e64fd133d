"""The paper's numbers and the tables of ``posehmm reproduce``: Tables 1, 1b and 3 as rows of
strings (ours, mean ± std over seeds, with the paper's number in brackets), as Markdown and CSV."""

from __future__ import annotations

import csv
import io
import json
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from .. import registry
from .protocol import json_safe

__all__ = ["PAPER", "PAPER_ORDER", "HIDE_PARTS", "RECOMMENDED_SUFFIX", "method_keys", "kind_of", "label", "baseline_kinds", "mean_std", "build_tables", "markdown",
           "write_outputs", "atomic_bytes"]

# Supplement Tables 1 and 3 (CMU), verbatim.
PAPER = {
    "pcc": {"walking": {"hmm": 0.5108, "gpdm": 0.7018, "erd": 0.5988, "tsbn": 0.7991, "hhmm-m": 0.7327, "hhmm-a": 0.8520},
            "running": {"hmm": 0.4291, "gpdm": 0.6811, "erd": 0.5716, "tsbn": 0.6735, "hhmm-m": 0.6472, "hhmm-a": 0.7576},
            "boxing": {"hmm": 0.2948, "gpdm": 0.7089, "erd": 0.8343, "tsbn": 0.8675, "hhmm-m": 0.6912, "hhmm-a": 0.8413}},
    "mse": {"walking": {"hmm": 0.9233, "gpdm": 0.1470, "erd": 0.6050, "tsbn": 0.1846, "hhmm-m": 0.1690, "hhmm-a": 0.1037},
            "running": {"hmm": 1.2206, "gpdm": 0.3723, "erd": 0.8448, "tsbn": 0.5181, "hhmm-m": 0.5061, "hhmm-a": 0.3153},
            "boxing": {"hmm": 1.0714, "gpdm": 0.2071, "erd": 0.2474, "tsbn": 0.1259, "hhmm-m": 0.2719, "hhmm-a": 0.1476}},
    "ssim": {"running": {"crbm": 0.8295, "erd": 0.3959, "tsbn": 0.3390, "hhmm-m": 0.4367, "hhmm-a": 0.2326, "training": 0.0931},
             "walking": {"crbm": 0.8276, "erd": 0.1921, "tsbn": 0.1342, "hhmm-m": 0.3516, "hhmm-a": 0.2114, "training": 0.0778},
             "boxing": {"crbm": 0.4735, "erd": 0.1301, "tsbn": 0.1804, "hhmm-m": 0.2562, "hhmm-a": 0.1087, "training": 0.0657}},
}

# Labels of the rows only the paper has; every model kind's label comes from the registry.
PAPER_LABELS = {"tsbn": "TSBN", "training": "Training"}
HIDE_PARTS = ("left_leg", "right_arm")


RECOMMENDED_SUFFIX = "+recommended"
"""A run of a kind with its recommended options (:attr:`~posehmm.registry.KindInfo.recommended`):
``"hhmm-m+recommended"``, beside the paper's ``"hhmm-m"``."""


def method_keys(config: dict) -> list[str]:
    """The runs of a ``reproduce`` configuration (``config["methods"]``, ``config["recommended"]``) in
    table order: each kind, followed by ``kind + RECOMMENDED_SUFFIX`` when it also runs recommended."""
    rec = set(config.get("recommended") or ())
    return [k for m in config["methods"] for k in ((m, m + RECOMMENDED_SUFFIX) if m in rec else (m,))]


def kind_of(method: str) -> str:
    """The model kind of a run key (``"hhmm-m+recommended"`` -> ``"hhmm-m"``)."""
    return method.removesuffix(RECOMMENDED_SUFFIX)


OPTION_LABELS = {"scale_floor": "standardising", "subject_offset": "subject level",
                 "eb_expectations": "EB from expectations"}
"""Table wording of the recommended options."""


def label(method: str) -> str:
    """The table label of a model kind (the registry's), of a paper-only row, of a kind with
    per-sequence centring (``"hhmm-m+centre"``), or of a kind run with its recommended options."""
    if method.endswith(RECOMMENDED_SUFFIX):
        opts = registry.info(kind_of(method)).recommended
        return label(kind_of(method)) + " (" + ", ".join(
            OPTION_LABELS.get(k, k) if k != "deltas" else f"deltas {v}" for k, v in opts.items() if k != "centre") + ")"
    base, _, last = method.rpartition("+")
    if base and last[:1] == "d" and last[1:].isdigit():
        return label(base) + f" + deltas {last[1:]}"
    if method.endswith("+centre"):
        return label(method[: -len("+centre")]) + " + centring"
    if method.endswith("+standardise"):
        return label(method[: -len("+standardise")]) + " + standardising"
    return PAPER_LABELS.get(method) or registry.info(method).label


def baseline_kinds() -> tuple[str, ...]:
    """The registered kinds without a number of states (the comparison baselines)."""
    return tuple(k for k in registry.kinds() if not registry.info(k).uses_states)


# Column order of the tables: ours first, then every method the paper reports for that metric.
PAPER_ORDER = ("hmm", "gpdm", "erd", "tsbn", "crbm", "hhmm-m", "hhmm-a", "training")


def mean_std(values: Sequence[float]) -> tuple[float, float]:
    """Mean and population std of the finite values (std NaN when fewer than two: no spread to show)."""
    v = np.asarray([x for x in values if x is not None and np.isfinite(x)], dtype=np.float64)
    if v.size == 0:
        return float("nan"), float("nan")
    return float(v.mean()), (float(v.std()) if v.size > 1 else float("nan"))


def _fmt(m: float, s: float | None = None) -> str:
    if not np.isfinite(m):
        return "–"
    return f"{m:.4f}" if s is None or not np.isfinite(s) else f"{m:.4f} ± {s:.4f}"


def _paper_methods(metric: str, actions: Sequence[str]) -> list[str]:
    """Methods the paper reports for ``metric`` on any of ``actions``, in :data:`PAPER_ORDER`."""
    have = {m for a in actions for m in PAPER[metric].get(a, {})}
    return [m for m in PAPER_ORDER if m in have]


def _paper_cell(metric: str, action: str, method: str) -> str:
    p = PAPER[metric].get(action, {}).get(method)
    return f"{p:.4f}" if p is not None else "–"


def build_tables(results: dict) -> dict[str, list[list[str]]]:
    """Tables 1 (PCC, MSE), 1b (same- vs cross-subject) and 3 (SSIM) as rows of strings: ours as
    mean ± std over seeds with the paper's number in brackets, then the paper's numbers for the
    methods that did not run."""
    tables: dict[str, list[list[str]]] = {}
    actions = list(results["actions"])
    methods = method_keys(results["config"])

    def ours(metric, a, m, key):
        res = results["actions"][a]["table"]
        if m not in res:
            return "–"
        cell = _fmt(*res[m][key])
        p = PAPER[metric].get(a, {}).get(m)
        return cell if p is None else f"{cell} [{p:.4f}]"

    for metric in ("pcc", "mse"):
        paper = [m for m in _paper_methods(metric, actions) if m not in methods]
        head = ["action"] + [f"{label(m)} (ours [paper])" for m in methods] + \
               [f"{label(m)} (paper)" for m in paper]
        rows = [head]
        for a in actions:
            row = [a] + [ours(metric, a, m, metric) for m in methods]
            rows.append(row + [_paper_cell(metric, a, m) for m in paper])
        tables[f"table1_{metric}"] = rows
    head = ["action", "test windows"] + [f"{label(m)} PCC / MSE" for m in methods]
    rows = [head]
    for a in actions:
        act = results["actions"][a]
        for name, n in (("same_subject", act["num_test"] - act["num_cross_subject"]),
                        ("cross_subject", act["num_cross_subject"])):
            if not n or not any(f"{name}_pcc" in act["table"].get(m, {}) for m in methods):
                continue
            row = [f"{a} ({name.replace('_', '-')})", str(n)]
            for m in methods:
                e = act["table"].get(m, {})
                row.append(f"{_fmt(e[f'{name}_pcc'][0])} / {_fmt(e[f'{name}_mse'][0])}" if f"{name}_pcc" in e else "–")
            rows.append(row)
    if len(rows) > 1:
        tables["table1_subjects"] = rows
    paper = [m for m in _paper_methods("ssim", actions) if m not in methods]
    head = ["action"] + [f"{label(m)} (ours [paper])" for m in methods] + ["Training (ours)"] + \
           [f"{label(m)} (paper)" for m in paper if m != "training"] + ["Training (paper)"]
    rows = [head]
    for a in actions:
        row = [a] + [ours("ssim", a, m, "ssim_vs_generated") for m in methods]
        row.append(_fmt(results["actions"][a]["ssim_training"]))
        row += [_paper_cell("ssim", a, m) for m in paper if m != "training"]
        row.append(_paper_cell("ssim", a, "training"))
        rows.append(row)
    tables["table3_ssim"] = rows
    return tables


def markdown(rows: list[list[str]]) -> str:
    out = ["| " + " | ".join(rows[0]) + " |", "|" + "---|" * len(rows[0])]
    out += ["| " + " | ".join(r) + " |" for r in rows[1:]]
    return "\n".join(out)


def atomic_bytes(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically (:func:`posehmm._files.atomic_write`)."""
    from .._files import atomic_write

    atomic_write(path, lambda f: f.write(data))


def _mhad_note(root: Path) -> str:
    """Why Tables 2 and 4 are empty: what the data directory holds of Berkeley MHAD."""
    folder = root / "berkeley_mhad"
    files = sorted(p.name for p in folder.rglob("*") if p.is_file()) if folder.is_dir() else []
    have = f"`{folder}` holds {len(files)} file(s)" + (f" ({', '.join(files[:4])})" if files else "")
    return (f"{have}. The paper's MHAD experiments train and test on jumping in place, jumping jacks and boxing "
            "from several subjects; the data directory has at most one recording of one subject and none of the "
            "other two actions, so there is no train/test split to run. The MHAD readers (optical-mocap text and "
            "BVH) stay tested, the BVH one on the real CMU file `cmu_mocap/bvh/16_15.bvh`.")


def write_outputs(out: Path, results: dict) -> None:
    """``tables.md``, one CSV per table and ``results.json`` in ``out`` (each written atomically)."""
    md = ["# posehmm reproduce", "",
          f"Data: `{results['data_dir']}`; {results['seconds']:.0f} s; configuration in `results.json`.",
          "Ours: mean ± std over seeds at Q = " + str(results["config"]["table_states"]) +
          " (the baselines CRBM, ERD, GPDM and TSBN have no Q; they run the first " + str(results["config"]["baseline_seeds"]) +
          " seed(s)); PCC/MSE averaged over the left-leg and right-arm conditions (first half of each test window hidden).",
          "Cells: ours, mean ± std over seeds, with the paper's number in [brackets]; methods that did not run "
          "have the paper's column only.",
          "SSIM: average largest SSIM against the other generated sequences (lower = more diverse).", ""]
    titles = {"table1_pcc": "Table 1: reconstruction PCC (CMU, higher is better)",
              "table1_mse": "Table 1: reconstruction MSE (CMU, z-units, lower is better)",
              "table1_subjects": "Table 1b: reconstruction PCC / MSE on same-subject and cross-subject test windows (mean over seeds)",
              "table3_ssim": "Table 3: average largest SSIM (CMU, lower is better)"}
    for key, rows in results["tables"].items():
        md += [f"## {titles[key]}", "", markdown(rows), ""]
        buf = io.StringIO()
        csv.writer(buf).writerows(rows)
        atomic_bytes(out / f"{key}.csv", buf.getvalue().encode())
    if results["skipped"]:
        md += ["## Skipped actions", ""] + [f"- {k}: {v}" for k, v in results["skipped"].items()] + [""]
    md += ["## Tables 2 and 4 (Berkeley MHAD): no data", "", _mhad_note(Path(results["data_dir"])), ""]
    md += ["The data used in this project was obtained from mocap.cs.cmu.edu. The database was created with "
           "funding from NSF EIA-0196217.", ""]
    atomic_bytes(out / "tables.md", "\n".join(md).encode())
    atomic_bytes(out / "results.json", json.dumps(json_safe(results), indent=1, allow_nan=False).encode())
