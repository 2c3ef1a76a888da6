"""Noise model: profiles, files, metadata, estimation from a log, propagation."""

from __future__ import annotations

import numpy as np
import pytest
from noise_helpers import noisy, push_log

from contact_residuals.errors import ContactResidualsError
from contact_residuals.io.log import log_from_dict
from contact_residuals.observers.noise import (
    STANDARD_PROFILE,
    estimate_noise,
    momentum_noise,
    noise_from_mapping,
    noise_from_metadata,
    read_noise_file,
    resolve_noise,
    robust_sigma,
    standard_noise,
)


def test_standard_profile_is_the_simulators() -> None:
    from contact_residuals.sim import STANDARD_NOISE

    assert STANDARD_PROFILE == STANDARD_NOISE
    sn = standard_noise(4, 2)
    assert sn.dq.shape == (4,) and sn.ft_force.shape == (2, 3)
    assert np.all(sn.ft_moment == 0.05) and sn.source == "standard"


def test_estimate_recovers_injected_levels_with_a_contact_in_the_log(talos) -> None:  # type: ignore[no-untyped-def]
    clean = push_log("talos", t0=0.3, duration=2.0)  # the push starts inside the log
    n = talos.n
    scale = {"dq": np.linspace(0.5, 3.0, n), "tau_motor": np.linspace(2.0, 0.5, n)}
    log = log_from_dict(noisy(clean, seed=3, scale=scale), talos)
    est = estimate_noise(log)
    np.testing.assert_allclose(est.dq, 1e-3 * scale["dq"], rtol=0.15)
    np.testing.assert_allclose(est.tau_motor, 0.05 * scale["tau_motor"], rtol=0.15)
    np.testing.assert_allclose(est.ft_force, 0.5, rtol=0.15)
    np.testing.assert_allclose(est.ft_moment, 0.05, rtol=0.15)
    np.testing.assert_allclose(est.base_linear_velocity, 1e-3, rtol=0.15)
    np.testing.assert_allclose(est.base_angular_velocity, 1e-3, rtol=0.15)
    # the noise-free log: far below the standard levels
    est0 = estimate_noise(log_from_dict(clean, talos))
    assert est0.dq.max() < 1e-5 and est0.ft_force.max() < 5e-3
    assert est0.tau_motor.max() < 5e-4


def test_robust_sigma_ignores_steps() -> None:
    rng = np.random.default_rng(0)
    x = rng.normal(0, 0.1, 5000)
    x[2500:] += 20.0  # a contact step
    assert robust_sigma(x) == pytest.approx(0.1, rel=0.06)
    with pytest.raises(ContactResidualsError):
        robust_sigma(np.zeros(5))


def test_mapping_file_and_metadata(tmp_path, talos) -> None:  # type: ignore[no-untyped-def]
    names = talos.joint_names
    frames = ["left_sole_link", "right_sole_link"]
    nm = noise_from_mapping(
        {"profile": "standard", "dq": {names[2]: 5e-3}, "ft_force": [0.1, 0.2]}, names, frames
    )
    assert nm.dq[2] == 5e-3 and nm.dq[0] == 1e-3
    np.testing.assert_allclose(nm.ft_force, [[0.1] * 3, [0.2] * 3])
    assert nm.tau_motor[0] == 0.05
    zero = noise_from_mapping({"dq": 2e-3}, names, frames)
    assert zero.tau_motor.max() == 0 and zero.dq.min() == 2e-3
    for bad in ({"dqq": 1.0}, {"dq": -1.0}, {"dq": {"nope": 1.0}}, {"ft_force": [1, 2, 3]}):
        with pytest.raises(ContactResidualsError):
            noise_from_mapping(bad, names, frames)
    f = tmp_path / "noise.toml"
    f.write_text('[noise]\nprofile = "standard"\ntau_motor = 0.1\n')
    fromfile = read_noise_file(f, names, frames)
    assert fromfile.tau_motor.max() == 0.1 and fromfile.dq.max() == 1e-3
    with pytest.raises(ContactResidualsError, match="cannot read"):
        read_noise_file(tmp_path / "missing.toml", names, frames)
    (tmp_path / "bad.toml").write_text("noise = [")
    with pytest.raises(ContactResidualsError):
        read_noise_file(tmp_path / "bad.toml", names, frames)
    # a simulated log declares its noise in its metadata
    log = log_from_dict(push_log("talos", t0=0.3, duration=1.2), talos)
    meta = noise_from_metadata(log.metadata, names, log.ft_frames)
    assert meta is not None and meta.dq.max() == 0.0  # the scenario is noise-free
    assert noise_from_metadata({}, names, frames) is None
    assert resolve_noise("standard", log, names, log.ft_frames).source == "standard"
    assert resolve_noise(None, log, names, log.ft_frames).source == "metadata"
    # noise added after the recording: the metadata understates it (warning, estimated)
    loud = log_from_dict(noisy(push_log("talos", t0=0.3, duration=1.2), seed=1), talos)
    with pytest.warns(UserWarning, match="declares less noise"):
        rn = resolve_noise(None, loud, names, loud.ft_frames)
    assert rn.source == "metadata+estimated"
    np.testing.assert_allclose(rn.dq, 1e-3, rtol=0.2)


def test_momentum_noise_matches_the_analytic_propagation(talos) -> None:  # type: ignore[no-untyped-def]
    """σ_p against H_fb, I0c and F of floating_base_terms (an independent route), σ_u of the
    joints at least the τ noise and, with q noise off, the F/T noise through J_fbᵀ."""
    from contact_residuals.dynamics.floating_base import floating_base_terms

    log = log_from_dict(push_log("talos", t0=0.3, duration=1.2), talos)
    st = log.state(0)
    frames = list(log.ft_frames)
    n = talos.n
    noise = standard_noise(n, len(frames))
    mn = momentum_noise(talos, st, noise, frames, log.ft_force[0], log.ft_moment[0], samples=3000)
    terms = floating_base_terms(talos, st)
    sp_int = np.sqrt((terms.H_fb**2) @ noise.dq**2)
    sp_ext = np.sqrt((terms.I0c**2) @ np.full(6, 1e-6) + (terms.F**2) @ noise.dq**2)
    np.testing.assert_allclose(mn.sigma_p, np.concatenate([sp_int, sp_ext]), rtol=0.08)
    assert np.all(mn.sigma_u[:n] >= 0.9 * 0.05)
    # F/T only: σ_u of the external force channels = the summed sensor force noise (F0)
    ft_only = noise_from_mapping({"ft_force": 0.5}, talos.joint_names, frames)
    mf = momentum_noise(talos, st, ft_only, frames, log.ft_force[0], log.ft_moment[0], 3000)
    np.testing.assert_allclose(mf.sigma_u[n + 3 :], 0.5 * np.sqrt(len(frames)), rtol=0.08)
    assert np.all(mn.lever > 0)
    with pytest.raises(ContactResidualsError, match="noise model has"):
        momentum_noise(talos, st, standard_noise(3, 2), frames)


def test_velocity_walk_recovers_a_random_walk_and_ignores_smooth_motion() -> None:
    from contact_residuals.observers.noise import velocity_walk

    rng = np.random.default_rng(4)
    inc = np.array([3e-5, 1e-5, 2e-5])
    t = np.arange(6000) * 1e-3
    smooth = 0.05 * np.sin(2 * np.pi * 0.5 * t)[:, None]  # true motion: dt³ jerk, negligible
    walk = np.cumsum(rng.normal(0.0, 1.0, (t.size, 3)) * inc, axis=0)
    np.testing.assert_allclose(velocity_walk(walk + smooth), inc, rtol=0.08)
    white = rng.normal(0.0, 1e-3, (t.size, 3))  # white noise is not a walk of the same level
    assert np.all(velocity_walk(white) > 1.5e-3)


def test_estimated_base_noise_goes_to_the_momentum_rate(talos) -> None:  # type: ignore[no-untyped-def]
    """A random-walk error of v0 (increments σ per sample) is white noise m σ / dt on the
    rate of the linear momentum (exact: h_lin = m v_com, ∂h_lin/∂v0 = m I), not on p."""
    import dataclasses

    from contact_residuals.dynamics.state import RobotState
    from contact_residuals.observers.noise import with_estimated_base

    n = talos.n
    state = RobotState(
        talos.reference_posture(), np.zeros(n), np.array([0, 0, 0, 1.0]), np.zeros(3), np.zeros(3)
    )
    base = standard_noise(n, 2)
    rng = np.random.default_rng(0)
    v = np.cumsum(rng.normal(0.0, 2e-5, (5000, 3)), axis=0)
    est = with_estimated_base(base, np.zeros((5000, 3)), v)
    assert np.all(est.base_linear_velocity == 0) and np.all(est.base_angular_velocity == 0)
    np.testing.assert_allclose(est.base_linear_velocity_walk, 2e-5, rtol=0.1)
    assert "estimated base" in est.source and "base_linear_velocity_walk" in est.as_dict()
    frames = list(talos.feet)
    no_walk = dataclasses.replace(est, base_linear_velocity_walk=np.zeros(3))
    mn0 = momentum_noise(talos, state, no_walk, frames, samples=2000)
    mn = momentum_noise(talos, state, est, frames, samples=2000)
    m = talos.total_mass
    extra = np.sqrt(mn.sigma_u[n + 3 :] ** 2 - mn0.sigma_u[n + 3 :] ** 2)
    np.testing.assert_allclose(extra, m * est.base_linear_velocity_walk / 1e-3, rtol=0.1)
    np.testing.assert_allclose(mn.sigma_p, mn0.sigma_p)  # the measured momentum: unchanged
    # the walk keys round-trip through a mapping (an estimate's metadata)
    back = noise_from_mapping(est.as_dict(), talos.joint_names, frames)
    np.testing.assert_allclose(back.base_linear_velocity_walk, est.base_linear_velocity_walk)
    with pytest.raises(ContactResidualsError, match="base_linear_velocity_walk"):
        noise_from_mapping({"base_linear_velocity_walk": -1.0}, talos.joint_names, frames)
