"""HHMM-A training speed on CMU walking, and the variance of the generator-gradient estimators.

Data (``--set``): ``subject35`` = CMU walking 35_01-35_10 from ``../shared/data`` (or ``--data``),
preprocessed as in method.md §5.2 at 30 fps (whole sequences unless ``--window``); ``dev`` = the
multi-subject dev walking set, every walking trial found (subjects 35, 02, 16), cut into 60-frame
windows with stride 10 as in the LOSO protocol. ``--centre`` trains with the per-sequence
standardising transform (scale floor 1), as the cross-subject models do. The generator starts from an
HHMM-M fit with ``Q`` states; then, for each discriminator, one epoch is run to compile and the
``--epochs`` epochs are timed (seconds per epoch exclude compilation and the discriminator's
initial EM). The 100-epoch projection is ``100 * s/epoch + compile + init``.

``--variance`` also measures, for the HHMM-M generator and the initial HMM-pair discriminator,
the variance across ``--repeats`` fresh batches of ``batch`` generated sequences of each
estimator's minibatch gradient (score function, reparameterised, pathwise).

Examples::

    python benchmarks/bench_adversarial.py                       # both discriminators, 10 epochs
    python benchmarks/bench_adversarial.py --epochs 100 --variance --json out.json
    python benchmarks/bench_adversarial.py --set dev --centre --epochs 100 --discriminators hmm --dtype float64
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--data", default=str(Path(__file__).resolve().parents[1] / ".." / "shared" / "data"))
    p.add_argument("--states", type=int, default=10)
    p.add_argument("--batch", type=int, default=8)
    p.add_argument("--epochs", type=int, default=10, help="timed epochs per discriminator (default 10)")
    p.add_argument("--discriminators", default="hmm,cnn")
    p.add_argument("--estimator", default="pathwise", choices=("score", "reparam", "pathwise"))
    p.add_argument("--window", type=int, default=None)
    p.add_argument("--set", default="subject35", choices=("subject35", "dev"), help="training data (see above)")
    p.add_argument("--centre", action="store_true", help="per-sequence standardising (scale floor 1)")
    p.add_argument("--dtype", default="float32", choices=("float32", "float64"))
    p.add_argument("--variance", action="store_true", help="also measure estimator variances")
    p.add_argument("--repeats", type=int, default=200, help="batches for --variance (default 200)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", default=None, help="write the results here as JSON")
    args = p.parse_args(argv)

    import jax

    if args.dtype == "float64":
        jax.config.update("jax_enable_x64", True)
    import jax.numpy as jnp
    import numpy as np

    from posehmm.data.preprocess import Pipeline, PreprocessConfig
    from posehmm.datasets import load_cmu
    from posehmm.hmm.batch import pad_batch
    from posehmm.learn import adversarial as adv
    from posehmm.learn.generator import to_unconstrained
    from posehmm.models.hhmm import HHMM

    if args.set == "dev":
        motions = load_cmu("walking", root=args.data, strict=False)
        seqs = Pipeline.fit(motions, PreprocessConfig(target_fps=30, window=60, stride=10)).transform_many(motions)
        name = "CMU walking, every subject (" + ", ".join(sorted({m.meta["trial"] for m in motions})) + ")"
    else:
        motions = load_cmu("walking", root=args.data, subjects=[35], trials=range(1, 11))
        seqs = Pipeline.fit(motions, PreprocessConfig(target_fps=30, window=args.window)).transform_many(motions)
        name = "CMU walking 35_01-35_10"
    seqs = [np.asarray(s, args.dtype) for s in seqs]
    lengths = [s.shape[0] for s in seqs]
    transform = {"centre": True, "scale_floor": 1.0} if args.centre else {}
    print(f"{name}: {len(seqs)} sequences, T = {min(lengths)}..{max(lengths)}, "
          f"D = {seqs[0].shape[1]}, Q = {args.states}, batch {args.batch}, {args.dtype}, "
          f"{os.cpu_count()} CPUs", flush=True)
    t0 = time.perf_counter()
    hhmm = HHMM(num_states=args.states, seed=args.seed, **transform).fit(seqs)
    t_m = time.perf_counter() - t0
    print(f"HHMM-M initialisation: {t_m:.1f} s ({hhmm.info.num_iterations} iterations)", flush=True)
    init = hhmm.hyper
    results = {"num_sequences": len(seqs), "lengths": lengths, "emission_dim": int(seqs[0].shape[1]),
               "states": args.states, "batch": args.batch, "dtype": args.dtype, "hhmm_m_seconds": t_m,
               "estimator": args.estimator, "set": args.set, "centre": args.centre, "discriminators": {}}
    for kind in args.discriminators.split(","):
        c0 = time.process_time()
        t0 = time.perf_counter()
        _, warm = adv.fit_adversarial(seqs, init, seed=args.seed, discriminator=kind, epochs=1,
                                      batch_size=args.batch, estimator=args.estimator, **transform)
        t_first = time.perf_counter() - t0
        t0 = time.perf_counter()
        c1 = time.process_time()
        hyper, info = adv.fit_adversarial(seqs, init, seed=args.seed, discriminator=kind, epochs=args.epochs,
                                          batch_size=args.batch, estimator=args.estimator, **transform)
        total = time.perf_counter() - t0
        cpu = time.process_time() - c1
        per_epoch = info.seconds / args.epochs
        init_s = total - info.seconds
        compile_s = warm.seconds - per_epoch
        projected = 100 * per_epoch + compile_s + init_s
        row = {"seconds_per_epoch": per_epoch, "cpu_seconds_per_epoch": cpu / args.epochs,
               "compile_seconds": compile_s, "init_seconds": init_s, "first_call_seconds": t_first,
               "first_call_cpu_seconds": c1 - c0, "projected_100_epochs_seconds": projected,
               "history": info.history()}
        results["discriminators"][kind] = row
        last = info.history()[-1]
        print(f"{kind:4s}: {per_epoch * 1e3:8.1f} ms/epoch (cpu {cpu / args.epochs * 1e3:.1f} ms), compile "
              f"{compile_s:.1f} s, discriminator init {init_s:.2f} s -> 100 epochs ~ {projected:.1f} s; "
              f"after {info.num_epochs} epochs D loss {last['d_loss']:.3f}, G loss {last['g_loss']:.3f}, "
              f"D acc real {last['d_accuracy_real']:.2f} fake {last['d_accuracy_fake']:.2f}", flush=True)
    if args.variance:
        gen = to_unconstrained(init)
        x, m = pad_batch(seqs, dtype=np.dtype(args.dtype))
        cfg = adv.AdversarialConfig(batch_size=args.batch)
        disc = adv.init_discriminator(jax.random.PRNGKey(args.seed), gen, x, m, cfg, seed=args.seed)
        mask = jnp.asarray(m[: args.batch])
        t0 = time.perf_counter()
        var = adv.gradient_variance(jax.random.PRNGKey(args.seed + 1), gen, disc, mask, num_repeats=args.repeats)
        results["variance"] = var
        print(f"gradient variance over {args.repeats} batches of {args.batch} (mean over entries; "
              f"|mean| in brackets), {time.perf_counter() - t0:.1f} s:")
        fields = ("prior_means", "prior_log_scale", "log_sigma", "log_concentration", "initial_logits")
        print("  estimator  " + "".join(f"{f:>28s}" for f in fields))
        for est, row in var.items():
            print(f"  {est:9s}  " + "".join(f"{row[f]:14.3e} [{row[f + '_mean']:9.2e}] " for f in fields))
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
