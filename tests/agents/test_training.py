"""Critical learning of embodied agents (torch_ising.agents.training): masks, clipping,
determinism, checkpoints and resume."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from torch_ising.agents.training import (
    TrainingConfig,
    checkpoint_path,
    load_checkpoint,
    train_embodied,
)
from torch_ising._utils.io import FileFormatError
from torch_ising.lattice.reference import ReferenceCorrelations

REF = ReferenceCorrelations.from_array(np.linspace(0.46, 0.72, 499))


def _config(**kw) -> TrainingConfig:
    base = dict(env="mountain-car", sizes=(1, 2), n_agents=3, trials=5, sweeps=13, seed=7,
                reset_every=2, backend="torch")
    base.update(kw)
    return TrainingConfig(**base)


def _same(a: dict, b: dict) -> bool:
    return all(torch.equal(a[k].params.J, b[k].params.J)
               and torch.equal(a[k].params.h, b[k].params.h)
               and all(torch.equal(a[k].logs[n], b[k].logs[n]) for n in a[k].logs)
               for k in a) and a.keys() == b.keys()


def _embodied_backends() -> set[str]:
    from torch_ising.sampler.registry import backend_names

    return set(backend_names("embodied"))


class _Stop(Exception):
    pass


def test_masks_and_clipping_hold_through_training():
    # A huge learning rate drives h and J into the clip on the first update, so clipping is
    # exercised (a plain mu = 0.01 run would never reach |J| = 2 in a few trials).
    cfg = _config(env="acrobot", sizes=(3,), learning_rate=40.0, trials=3)
    agents = train_embodied(cfg, reference=REF)[3]
    J, h = agents.params.J, agents.params.h
    mask = agents.topology.coupling_mask
    assert bool((J[:, ~mask] == 0).all())                    # forbidden pairs stay exactly 0
    assert bool((h[:, list(agents.topology.group("sensors"))] == 0).all())
    assert float(J.abs().max()) == 2.0 and float(h.abs().max()) <= 2.0
    assert float(J[:, mask].abs().min()) > 0                 # allowed pairs did learn
    assert agents.logs["fit_error"].shape == (3, 3)
    assert bool((agents.logs["max_height"] >= agents.logs["mean_height"]).all())


def test_same_seed_same_result_other_seed_differs():
    a = train_embodied(_config(), reference=REF)
    b = train_embodied(_config(), reference=REF)
    c = train_embodied(_config(seed=8), reference=REF)
    assert _same(a, b)
    assert not torch.equal(a[2].params.J, c[2].params.J)


def test_size_result_does_not_depend_on_other_sizes():
    both = train_embodied(_config(), reference=REF)
    alone = train_embodied(_config(sizes=(2,)), reference=REF)
    assert torch.equal(both[2].params.J, alone[2].params.J)


@pytest.mark.parametrize("backend", ["torch", "numba"])
def test_resume_after_a_crash_is_bit_identical(tmp_path, backend):
    if backend not in _embodied_backends():
        pytest.skip(f"embodied backend {backend!r} is not registered")
    cfg = _config(backend=backend, trials=7)
    whole = train_embodied(cfg, reference=REF)

    def crash(n_hidden, ts):               # die after trial 3 of size 2: last checkpoint at 2
        if n_hidden == 2 and ts.trial == 3:
            raise _Stop

    with pytest.raises(_Stop):
        train_embodied(cfg, reference=REF, checkpoint_dir=tmp_path, checkpoint_every=2,
                       callback=crash)
    assert int(np.load(checkpoint_path(tmp_path, 2))["trial"]) == 2
    resumed = train_embodied(cfg, reference=REF, checkpoint_dir=tmp_path, resume=True,
                             checkpoint_every=2)
    assert _same(whole, resumed)
    assert resumed[2].logs["fit_error"].shape == (7, 3)


def test_resume_in_slices_and_with_more_trials_is_bit_identical(tmp_path):
    cfg = _config(trials=6)
    whole = train_embodied(cfg, reference=REF)
    train_embodied(_config(trials=3), reference=REF, checkpoint_dir=tmp_path, checkpoint_every=5)
    train_embodied(cfg, reference=REF, checkpoint_dir=tmp_path, resume=True, max_trials=2)
    resumed = train_embodied(cfg, reference=REF, checkpoint_dir=tmp_path, resume=True)
    assert _same(whole, resumed)


def test_existing_checkpoint_needs_resume_and_foreign_ones_are_refused(tmp_path):
    cfg = _config(sizes=(1,), trials=2)
    train_embodied(cfg, reference=REF, checkpoint_dir=tmp_path)
    path = checkpoint_path(tmp_path, 1)
    before = path.read_bytes()
    with pytest.raises(ValueError, match="resume"):
        train_embodied(cfg, reference=REF, checkpoint_dir=tmp_path)
    for change, word in [(dict(env="acrobot"), "env"), (dict(seed=8), "seed"),
                         (dict(sweeps=14), "sweeps"), (dict(n_agents=2), "n_agents"),
                         (dict(sizes=(1, 2)), "sizes")]:
        with pytest.raises(ValueError, match=f"another training configuration.*{word}"):
            train_embodied(_config(**{**dict(sizes=(1,), trials=2), **change}), reference=REF,
                           checkpoint_dir=tmp_path, resume=True)
        assert path.read_bytes() == before
    with pytest.raises(ValueError, match="N_h"):
        load_checkpoint(path, cfg, 2)
    path.write_bytes(before[: len(before) // 2])             # a truncated (corrupt) file
    corrupt = path.read_bytes()
    with pytest.raises(FileFormatError, match="not a readable"):
        train_embodied(cfg, reference=REF, checkpoint_dir=tmp_path, resume=True)
    assert path.read_bytes() == corrupt


def test_bad_configuration_is_refused():
    with pytest.raises(ValueError, match="known environments"):
        _config(env="pendulum")
    with pytest.raises(ValueError, match=r"sizes \(--hidden\)"):
        _config(sizes=(0,))
    with pytest.raises(ValueError, match="sweeps"):
        _config(sweeps=0)
    with pytest.raises(ValueError, match="checkpoint_every"):
        train_embodied(_config(), checkpoint_every=0, reference=REF)
    with pytest.raises(ValueError, match="unknown backend 'cuda-magic'"):
        train_embodied(_config(backend="cuda-magic"), reference=REF)


def test_short_training_reduces_the_fit_error():
    # mu = 0.1 instead of 0.01 so that ten short trials move J far enough; with 100 sweeps per
    # trial the fit error's noise (~0.02) is small next to the expected drop (~0.2).
    cfg = TrainingConfig("mountain-car", (2,), n_agents=4, trials=10, sweeps=100, seed=1,
                         learning_rate=0.1, backend="torch")
    fit = train_embodied(cfg, reference=ReferenceCorrelations.default())[2].logs["fit_error"]
    first, last = fit[:2].mean(0), fit[-2:].mean(0)
    assert bool((last < first - 0.05).all()), (first, last)


def test_state_and_environment_reset_every_reset_every_trials():
    import dataclasses

    resets: list[int] = []

    def spy(n_hidden, ts):
        if ts.trial == 1:                  # wrap the embodiment's reset once trial 0 is done
            emb = ts.agents.embodiment
            ts.agents.embodiment = dataclasses.replace(
                emb, reset=lambda b, g, d: (resets.append(ts.trial), emb.reset(b, g, d))[1])

    train_embodied(_config(sizes=(1,), trials=7, reset_every=3), reference=REF, callback=spy)
    assert resets == [3, 6]                # resets before trials 3 and 6 (and 0, unwatched)


def test_float32_training_resumes_bit_identically(tmp_path):
    cfg = _config(sizes=(2,), trials=3, dtype="float32")
    whole = train_embodied(cfg, reference=REF)
    train_embodied(cfg, reference=REF, checkpoint_dir=tmp_path, max_trials=1)
    resumed = train_embodied(cfg, reference=REF, checkpoint_dir=tmp_path, resume=True)
    assert whole[2].params.dtype == torch.float32
    assert _same(whole, resumed)


def _edit_checkpoint(path, **change):
    from torch_ising._utils.io import load_npz, save_npz_atomic, settings_of
    data = dict(load_npz(path))
    settings = settings_of(data)
    data.pop("settings_json")
    for key, fn in change.items():
        data[key] = fn(data[key].copy())
    save_npz_atomic(path, data, settings=settings)


def _set(index, value):
    def fn(a):
        a[index] = value
        return a
    return fn


@pytest.mark.parametrize("env", ["mountain-car", "acrobot"])
@pytest.mark.parametrize("key,fn,message", [
    ("field", _set((0, 0), np.inf), "field contains NaN or inf"),
    ("field", _set((0, 0), 0.5), "field must be \\+-1 on the sensor units"),
    ("field", _set((0, -1), 1.0), "0 elsewhere"),
    ("env_state", _set((1, 0), 50.0), r"env_state\[1, 0\] = 50.0 is outside"),
    ("env_state", _set((0, 1), 30.0), r"env_state\[0, 1\] = 30.0 is outside"),
    ("env_state", _set((0, 0), np.nan), "env_state contains NaN"),
    ("env_state", lambda a: a[:, :1], "env_state has shape"),
    ("state", _set((0, 0), 0.5), "exactly -1 or \\+1"),
    ("h", _set((0, -1), 3.0), "h exceeds the clip bound"),
    ("references", _set((0, 0, 0), 1.5), "references must lie in \\[-1, 1\\]"),
    ("m_target", _set((0, 0), np.inf), "m_target contains NaN or inf"),
    ("fit_error", _set((0, 0), np.nan), "fit_error contains NaN"),
    ("wall_time_s", lambda a: np.float64(np.inf), "wall_time_s contains NaN"),
    ("trial", lambda a: np.float64(a), "trial must be an integer scalar"),
    ("generator_state", lambda a: a.astype(np.float64), "1-D uint8"),
    ("generator_state", lambda a: a[:100], "cannot be restored"),
    ("J", lambda a: a.astype(np.complex128), "J must hold real numbers"),
])
def test_impossible_checkpoint_values_are_refused_naming_the_file(tmp_path, env, key, fn,
                                                                 message):
    cfg = _config(env=env, sizes=(1,), trials=2)
    train_embodied(cfg, reference=REF, checkpoint_dir=tmp_path)
    path = checkpoint_path(tmp_path, 1)
    load_checkpoint(path, cfg, 1)  # the untouched checkpoint loads
    _edit_checkpoint(path, **{key: fn})
    with pytest.raises(FileFormatError, match=message) as info:
        train_embodied(_config(env=env, sizes=(1,), trials=3), reference=REF,
                       checkpoint_dir=tmp_path, resume=True)
    assert str(path) in str(info.value)


def test_float32_checkpoint_at_the_environment_limits_still_loads(tmp_path):
    # The step clips in float32, so a state exactly at a (float32-rounded) bound is valid.
    cfg = _config(sizes=(1,), trials=2, dtype="float32")
    train_embodied(cfg, reference=REF, checkpoint_dir=tmp_path)
    path = checkpoint_path(tmp_path, 1)
    _edit_checkpoint(path, env_state=lambda a: np.tile(np.array([np.pi / 6, 0.045], np.float32),
                                                       (a.shape[0], 1)))
    ts = load_checkpoint(path, cfg, 1)
    assert ts.env_state.dtype == torch.float32


@pytest.mark.parametrize("seed,error", [(-1, ValueError), (2 ** 63, ValueError),
                                        (1.5, TypeError), (True, TypeError)])
def test_seed_must_be_an_integer_within_the_generator_range(seed, error):
    with pytest.raises(error, match="seed"):
        _config(seed=seed)
    assert _config(seed=2 ** 63 - 1).seed == 2 ** 63 - 1


def test_a_moment_matching_rule_trains_agents_and_is_part_of_the_configuration(tmp_path):
    """The trainer takes any rule: moment matching to a fixed target (all correlations 0.3,
    means 0) lowers its own fit error (RMS of c - c*, from ~0.5 towards 0: with mu = 0.1 over
    10 trials of 100 sweeps the drop is ~0.1, the noise ~0.02), the settings record the rule,
    and a checkpoint of the critical rule does not resume under another one."""
    from torch_ising.learning.rules import MomentMatching

    n = 2 + 4 + 2  # N_h = 2 with the built-in body's 4 sensors and 2 motors
    target = MomentMatching(torch.zeros(n, dtype=torch.float64),
                            torch.full((n, n), 0.3, dtype=torch.float64))
    cfg = TrainingConfig("mountain-car", (2,), n_agents=3, trials=10, sweeps=100, seed=1,
                         learning_rate=0.1, backend="torch", rule=target)
    agents = train_embodied(cfg, reference=REF)[2]
    fit = agents.logs["fit_error"]
    assert bool((fit[-2:].mean(0) < fit[:2].mean(0) - 0.05).all()), fit
    assert cfg.as_settings()["rule"] == "moment-matching"
    assert "rule" not in _config().as_settings()  # the paper's configuration is unchanged
    factory = TrainingConfig("mountain-car", (2,), n_agents=3, trials=1, sweeps=10,
                             backend="torch", rule=lambda a: target)
    assert factory.rule_for(None) is target
    train_embodied(_config(sizes=(1,), trials=2), reference=REF, checkpoint_dir=tmp_path)
    with pytest.raises(ValueError, match="another training configuration.*rule"):
        train_embodied(_config(sizes=(1,), trials=2, rule=target), reference=REF,
                       checkpoint_dir=tmp_path, resume=True)
    with pytest.raises(TypeError, match="rule must be a learning rule"):
        _config(rule=3)
