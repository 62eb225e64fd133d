"""``posehmm reproduce``: the paper's experiments (Tables 1 and 3, Fig. 1) on a data directory."""

from __future__ import annotations

from ._options import POLICY, add_force, add_quiet, int_at_least, seed_type


def register(sub) -> None:
    rp = sub.add_parser("reproduce", help="run the paper's experiments (Tables 1 and 3, Fig. 1) on a data directory",
                        description="Fit HMM, HHMM-M, HHMM-A (and baselines) for every action found in DIR, "
                                    "evaluate them and write tables (Markdown, CSV), figures, an animation per "
                                    "action and results.json into RESULTS (a new folder, which appears when "
                                    "the run is complete). " + POLICY)
    rp.add_argument("--data-dir", required=True, metavar="DIR", help="motion-capture root (e.g. ../shared/data)")
    rp.add_argument("--out", required=True, metavar="RESULTS", help="output directory")
    rp.add_argument("--quick", action="store_true", help="one seed, Q in {5, 10}, few adversarial epochs (~minutes)")
    rp.add_argument("--protocol", choices=("paper", "loso"), default="paper",
                    help="paper: the documented trial splits, Tables 1 and 3 and Fig. 1 (default); loso: leave one "
                         "subject out per action (posehmm.experiments.loso), same- and cross-subject reconstruction "
                         "tables (tables_loso.md, loso.json); it uses --actions, --methods, --table-states (Q), "
                         "--seeds, --epochs and --quick")
    rp.add_argument("--actions", nargs="+", help="subset of actions (walking running boxing jumping_jacks)")
    rp.add_argument("--methods", nargs="+", help="model kinds (default: hmm hhmm-m hhmm-a crbm erd gpdm tsbn; --quick: hmm hhmm-m hhmm-a; "
                         "aliases ml, adversarial)")
    rp.add_argument("--states", nargs="+", type=int_at_least(2), help="Q values of the sweep (Fig. 1)")
    rp.add_argument("--table-states", type=int_at_least(2), help="Q used for the tables (default 10)")
    rp.add_argument("--seeds", nargs="+", type=seed_type, help="seeds (default 0 1 2; --quick: 0)")
    rp.add_argument("--epochs", type=int_at_least(1), help="adversarial epochs per HHMM-A fit")
    rp.add_argument("--baseline-seeds", type=int_at_least(1), metavar="N",
                    help="run the baselines (crbm erd gpdm tsbn) on the first N seeds (default 3: every default seed)")
    rp.add_argument("--baseline-option", action="append", default=[], metavar="METHOD.NAME=VALUE",
                    help="constructor argument of a baseline, e.g. erd.num_steps=500 (repeatable)")
    rp.add_argument("--no-animation", action="store_true", help="skip the GIFs of generated motion")
    rp.add_argument("--jobs", type=int_at_least(1), default=1, metavar="N",
                    help="run up to N actions at once in worker processes (default 1; the numbers do not depend on it)")
    rp.add_argument("--figure-format", choices=("png", "pdf", "svg"), default="png",
                    help="format of Fig. 1 and the reconstruction figures: png (raster, default) or pdf/svg (vector)")
    add_quiet(rp, "no progress lines on stderr")
    add_force(rp)
    rp.set_defaults(func=run_reproduce, x64=True)


def _baseline_options(items: list[str]) -> dict:
    """``["erd.num_steps=500", ...]`` -> ``{"erd": {"num_steps": 500}}`` (values parsed as JSON when they can be)."""
    import json

    from ..errors import InvalidValueError

    out: dict = {}
    for item in items:
        key, sep, value = item.partition("=")
        method, dot, name = key.partition(".")
        if not sep or not dot or not method or not name:
            raise InvalidValueError(f"--baseline-option {item!r}: expected METHOD.NAME=VALUE, e.g. erd.num_steps=500")
        try:
            parsed = json.loads(value)
        except ValueError:
            parsed = value
        out.setdefault(method, {})[name] = parsed
    return out


def _log(args):
    """Where the progress lines go: stderr, or nowhere with ``--quiet``."""
    import sys

    return None if args.quiet else (lambda s: print(s, file=sys.stderr, flush=True))


def run_reproduce(args) -> int:
    from dataclasses import replace

    from .._files import atomic_dir
    from ..experiments.reproduce import ReproduceConfig, reproduce
    from ._options import check_output

    from pathlib import Path

    from ..errors import InvalidValueError

    if not Path(args.data_dir).is_dir():
        raise InvalidValueError(f"--data-dir {args.data_dir}: no such folder")
    if args.protocol == "loso":
        return _run_loso(args)
    cfg = ReproduceConfig.quick() if args.quick else ReproduceConfig()
    changes = {}
    if args.actions:
        changes["actions"] = tuple(args.actions)
    if args.methods:
        from .. import registry

        methods = tuple(registry.canonical(m) for m in args.methods)   # aliases (ml, adversarial) accepted
        changes["methods"] = methods
        changes["sweep_methods"] = tuple(m for m in cfg.sweep_methods if m in methods)
    if args.states:
        changes["states"] = tuple(args.states)
    if args.table_states is not None:
        changes["table_states"] = args.table_states
    if args.seeds:
        changes["seeds"] = tuple(args.seeds)
    if args.epochs is not None:
        changes["adversarial_epochs"] = args.epochs
    if args.no_animation:
        changes["animate"] = False
    if args.figure_format != "png":
        changes["figure_format"] = args.figure_format
    if args.jobs != 1:
        changes["jobs"] = args.jobs
    if args.baseline_seeds is not None:
        changes["baseline_seeds"] = args.baseline_seeds
    if args.baseline_option:
        changes["baseline_options"] = _baseline_options(args.baseline_option)
    cfg = replace(cfg, **changes)
    cfg.validate()
    out = check_output("--out", args.out, suffixes=None, inputs=[args.data_dir], force=args.force, folder=True)
    with atomic_dir(out) as tmp:
        results = reproduce(args.data_dir, tmp, cfg, log=_log(args))
    print(f"wrote {Path(args.out) / 'tables.md'}, results.json, CSVs and figures in {results['seconds']:.0f} s")
    return 0


def _run_loso(args) -> int:
    from .._files import atomic_dir
    from ..experiments.loso import LosoConfig, run_loso, write_loso
    from ._options import check_output

    cfg = LosoConfig(adversarial_epochs=3) if args.quick else LosoConfig()
    if args.actions:
        cfg.actions = tuple(args.actions)
    if args.methods:
        cfg.methods = tuple(args.methods)
    if args.table_states is not None:
        cfg.num_states = args.table_states
    if args.seeds:
        cfg.seeds = tuple(args.seeds)
    if args.epochs is not None:
        cfg.adversarial_epochs = args.epochs
    cfg.validate()
    out = check_output("--out", args.out, suffixes=None, inputs=[args.data_dir], force=args.force, folder=True)
    with atomic_dir(out) as tmp:
        results = run_loso(args.data_dir, cfg, log=_log(args))
        write_loso(tmp, results)
    from pathlib import Path

    print(f"wrote {Path(args.out) / 'tables_loso.md'} and loso.json in {results['seconds']:.0f} s")
    return 0
