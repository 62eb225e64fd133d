"""``posehmm score``: per-frame held-out log-likelihood of mocap files under a model file."""

from __future__ import annotations

import json


def register(sub) -> None:
    s = sub.add_parser("score", help="per-frame held-out log-likelihood of mocap files under a model",
                       description="Preprocess FILES with the model's stored pipeline and report the per-frame "
                                   "log-likelihood (HHMM: theta MAP-adapted to each sequence by default).")
    s.add_argument("--model", required=True, help="model file written by 'posehmm fit'")
    s.add_argument("files", nargs="+", metavar="FILES", help="motion files or 'demo'")
    s.add_argument("--asf", help="ASF skeleton for AMC files")
    s.add_argument("--no-adapt", action="store_true", help="HHMM: score at the prior mean instead of adapting")
    s.add_argument("--mc", type=int, default=0, metavar="S",
                   help="HHMM: Monte Carlo estimate over S draws theta ~ prior (needs --seed)")
    s.add_argument("--seed", type=int, default=0, help="seed of the Monte Carlo draws (default 0)")
    s.add_argument("--json", action="store_true", help="print JSON (default: a text summary)")
    s.set_defaults(func=run_score, x64=True)


def run_score(args) -> int:
    from .. import registry
    from ..errors import InvalidValueError
    from ._common import model_sequences, pipeline_of

    if args.mc < 0:
        raise InvalidValueError(f"--mc must be >= 0, got {args.mc}")
    import jax

    from ..models.io import load

    model = load(args.model)
    if not model.has_likelihood:
        scorable = [k for k in registry.kinds() if registry.model_class(k).has_likelihood]
        raise InvalidValueError(f"{args.model}: a {model.kind} model has no likelihood to score; "
                                f"score works on {', '.join(scorable)} models")
    if not model.hierarchical and (args.mc or args.no_adapt):
        flag = "--mc" if args.mc else "--no-adapt"
        hierarchical = [k for k in registry.kinds() if registry.model_class(k).hierarchical]
        raise InvalidValueError(f"{flag}: only for hierarchical models ({', '.join(hierarchical)}); {args.model} is a "
                                f"{model.kind} model with one fixed set of parameters")
    pipeline = pipeline_of(model, args.model)
    sources, seqs = model_sequences(args.files, args.asf, pipeline)
    score = model.score(seqs, adapt=not args.no_adapt, num_samples=args.mc,
                        key=jax.random.PRNGKey(args.seed) if args.mc else None)
    result = {"model": str(args.model), "kind": model.kind,
              "adapted": model.hierarchical and not args.no_adapt and not args.mc,
              "monte_carlo_samples": args.mc,
              "per_frame_log_likelihood": score.per_frame_log_likelihood,
              "per_sequence": [{"source": src, "frames": int(t), "log_likelihood": float(ll),
                                "per_frame_log_likelihood": float(pf)}
                               for src, t, ll, pf in zip(sources, score.num_frames, score.log_likelihood,
                                                         score.per_sequence)]}
    if args.json:
        print(json.dumps(result))
    else:
        print(f"per-frame log-likelihood {score.per_frame_log_likelihood:.6g} over {len(seqs)} sequences")
        for row in result["per_sequence"]:
            print(f"  {row['per_frame_log_likelihood']:12.6g}  {row['frames']:5d} frames  {row['source']}")
    return 0
