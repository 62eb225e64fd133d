"""Every kind's configuration: bounds declared once, coerced exactly, refused with the field's name."""

import dataclasses
import warnings

import numpy as np
import pytest

from posehmm import registry
from posehmm.configs import AdversarialConfig, EBConfig, ERDConfig, HMMConfig, TSBNConfig, fields
from posehmm.configs.hmm import MAX_SEED
from posehmm.errors import InvalidValueError


def test_ints_are_kept_exactly_and_numpy_scalars_become_python_types():
    assert HMMConfig(seed=2 ** 53 + 1).seed == 2 ** 53 + 1          # no detour through float
    assert HMMConfig(seed=MAX_SEED).seed == MAX_SEED
    c = EBConfig(num_states=np.int64(5), tie_means=np.True_, tol=np.float32(0.5), max_iter=7.0)
    assert (c.num_states, c.tie_means, c.tol, c.max_iter) == (5, True, 0.5, 7)
    assert type(c.num_states) is int and type(c.tie_means) is bool and type(c.tol) is float
    assert AdversarialConfig(learn=["pi", "eta"]).learn == ("pi", "eta")        # JSON lists: a hashable tuple
    assert ERDConfig(encoder_sizes=[]).encoder_sizes == ()                      # a plain LSTM


@pytest.mark.parametrize("cls, values, message", [
    (HMMConfig, {"seed": MAX_SEED + 1}, r"seed must be an int in \[0, 9223372036854775807\]"),
    (HMMConfig, {"num_states": 0}, r"num_states must be an int in \[1, 1000\], got 0"),
    (EBConfig, {"num_states": 2.5}, "num_states must be an int"),
    (EBConfig, {"num_states": np.True_}, "num_states must be an int"),
    (EBConfig, {"tie_means": 1}, "tie_means must be true or false"),
    (EBConfig, {"tol": float("nan")}, "tol must be a finite number >= 0"),
    (EBConfig, {"transition_update": "median"}, "transition_update must be one of 'mean', 'mode'"),
    (AdversarialConfig, {"momentum": 1.0}, r"momentum must be a finite number in \[0, 1\)"),
    (AdversarialConfig, {"smoothing": 4}, "smoothing must be an odd int"),
    (AdversarialConfig, {"learn": ["mu"]}, "learn must name some of 'pi'"),
    (TSBNConfig, {"num_samples": 1}, r"TSBN num_samples must be an int >= 2 \(the baseline"),
])
def test_values_out_of_bounds_are_refused_naming_the_field(cls, values, message):
    with pytest.raises(InvalidValueError, match=message):
        cls(**values)


def test_stored_or_given_options_are_checked_against_the_kind_bounds():
    assert registry.check_options("erd", {"num_steps": 5.0}) == {"num_steps": 5}
    with pytest.raises(InvalidValueError, match=r"crbm: num_gibbs must be an int in \[1, 10000\]"):
        registry.check_options("crbm", {"num_gibbs": 10 ** 9})
    with pytest.raises(InvalidValueError, match="unknown option.*bogus"):
        registry.check_options("hhmm-a", {"bogus": 1})
    assert registry.check_options("hhmm-a", {"epochs": 3, "tie_means": False}) == {"epochs": 3, "tie_means": False}


def test_every_flag_of_fit_comes_from_a_config_field_with_its_bounds():
    from posehmm.cli.fit import kind_flags

    flags = kind_flags()
    assert {"--centre", "--scale-floor", "--epochs", "--learn", "--anchor"} <= set(flags)
    for name, (dest, flag, bounds, kinds) in flags.items():
        for kind in kinds:
            field = next(f for c in registry.config_classes(kind) for f in dataclasses.fields(c) if f.name == dest)
            assert fields.flag(field).name == name and bounds.kind == fields.bounds(field).kind


def test_moved_names_warn_and_still_work():
    import posehmm.baselines as baselines
    import posehmm.models.base as base
    import posehmm.models.hhmm as hhmm
    from posehmm import transform
    from posehmm.learn import generator

    with pytest.warns(DeprecationWarning, match="posehmm.transform.centre_on_observed"):
        assert base.centre_on_observed is transform.centre_on_observed
    with pytest.warns(DeprecationWarning, match="sample_theta"):
        assert hhmm.sample_theta is generator.sample_theta
    with pytest.warns(DeprecationWarning, match="registry.model_class"):
        assert set(baselines.METHODS) == {"crbm", "erd", "gpdm", "tsbn"}
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(AttributeError):
            base.nothing_here


def test_a_model_file_with_a_stored_value_out_of_bounds_is_refused_naming_the_file(tmp_path):
    import json

    from posehmm.errors import ModelFileError
    from posehmm.models import GaussianHMM, load
    from posehmm.baselines import CRBM

    rng = np.random.default_rng(0)
    seqs = [rng.normal(size=(30, 2)) for _ in range(3)]
    for model, field, bad in ((GaussianHMM(num_states=2, max_iter=2).fit(seqs), "n_init", 10 ** 6),
                              (CRBM(num_hidden=3, num_epochs=1, order=1, num_seed_windows=2).fit(seqs, progress=False),
                               "num_gibbs", 10 ** 9)):
        path = tmp_path / f"{model.kind}.npz"
        model.save(path)
        with np.load(path, allow_pickle=False) as z:
            arrays = dict(z.items())
        key = next(k for k in arrays if "meta" in k)
        meta = json.loads(str(arrays[key]))
        params = meta["config"]["params"] if model.kind == "crbm" else meta["config"]
        params[field] = bad
        arrays[key] = np.array(json.dumps(meta))
        np.savez(path, **arrays)
        with pytest.raises(ModelFileError, match=rf"{path.name}: stored config: .*{field} must be an int"):
            load(path)
