"""EstimateOptions: one typed, serialisable, validated object for the estimate settings."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
from conftest import robot_named
from helpers import make_log
from hypothesis import given, settings
from hypothesis import strategies as st

from contact_residuals.errors import ContactResidualsError
from contact_residuals.io.log import log_from_dict
from contact_residuals.observers.noise import noise_from_mapping, standard_noise
from contact_residuals.pipeline.estimation import estimate_log, with_settings
from contact_residuals.pipeline.options import CHOICES, EstimateOptions

gains = st.one_of(
    st.floats(0.1, 500.0),
    st.lists(st.floats(0.1, 500.0), min_size=1, max_size=8).map(tuple),
)


@st.composite
def any_options(draw: st.DrawFn) -> EstimateOptions:
    kw = {
        "gain_internal": draw(gains),
        "gain_external": draw(gains),
        "gain_classical": draw(st.one_of(st.none(), gains)),
        "classical": draw(st.booleans()),
        "localize": draw(st.booleans()),
        "settle_s": draw(st.one_of(st.none(), st.floats(0.0, 5.0))),
        "noise": draw(st.sampled_from([None, "standard", "noise.toml", {"q": 1e-4}])),
    }
    for name, values in CHOICES.items():
        default = EstimateOptions.__dataclass_fields__[name].default
        pool = [*values, None] if default is None else list(values)
        kw[name] = draw(st.sampled_from(pool))
    return EstimateOptions(**kw)


@settings(max_examples=60, deadline=None)
@given(any_options())
def test_round_trips(opts: EstimateOptions) -> None:
    assert EstimateOptions.from_dict(opts.to_dict()) == opts
    assert EstimateOptions.from_json(opts.to_json()) == opts
    assert EstimateOptions.from_json(opts.to_json()).digest() == opts.digest()
    json.loads(opts.to_json())  # plain JSON
    # every field is serialised: changing any one changes the digest
    other = opts.replace(localize=not opts.localize)
    assert other.digest() != opts.digest()


def test_defaults_and_derived() -> None:
    o = EstimateOptions()
    assert o.observer_kind == "first-order" and o.classical_gain == 50.0 and o.streamable
    assert EstimateOptions(noise="standard").observer_kind == "kalman"
    assert not EstimateOptions(noise="standard").streamable
    assert not EstimateOptions(localize=True).streamable
    assert not EstimateOptions(base_state="imu").streamable
    assert EstimateOptions(gain_internal=20).classical_gain == 20.0
    assert EstimateOptions(gain_internal=[20, 30]).classical_gain == 50.0
    assert EstimateOptions(gain_internal=np.array([1.0, 2.0])).gain_internal == (1.0, 2.0)
    with pytest.raises(dataclasses.FrozenInstanceError):
        o.localize = True  # type: ignore[misc]


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"gain_internal": -1.0}, "gain_internal gains must be positive"),
        ({"gain_external": "x"}, "gain_external must be numeric"),
        ({"gain_external": [[1.0]]}, "a number or a list"),
        ({"observer": "kalmann"}, "observer must be one of"),
        ({"base_state": None}, "base_state must be one of"),
        ({"calibration": "first-second"}, "calibration must be one of"),
        ({"torque_hold": "zoh"}, "torque_hold must be one of"),
        ({"classical": "yes"}, "classical must be true or false"),
        ({"settle_s": -0.1}, "settle_s must be >= 0"),
        ({"settle_s": float("nan")}, "settle_s must be a number"),
        ({"noise": 3}, "option noise must be"),
        ({"noise": ""}, "noise must not be empty"),
    ],
)
def test_validation(change: dict[str, object], message: str) -> None:
    with pytest.raises(ContactResidualsError, match=message):
        EstimateOptions(**change)  # type: ignore[arg-type]


def test_from_dict_errors() -> None:
    with pytest.raises(ContactResidualsError, match="unknown estimate option 'gain'"):
        EstimateOptions.from_dict({"gain": 1.0})
    with pytest.raises(ContactResidualsError, match="invalid JSON"):
        EstimateOptions.from_json("{")
    with pytest.raises(ContactResidualsError, match="a JSON object"):
        EstimateOptions.from_json("[1]")
    with pytest.raises(TypeError, match="unexpected estimate setting 'gain'"):
        with_settings(None, {"gain": 1.0})


def test_sensor_noise_becomes_levels() -> None:
    """A SensorNoise given as an option is stored as its levels and resolves to itself."""
    robot = robot_named("talos")
    nz = standard_noise(robot.n, 2)
    opts = EstimateOptions(noise=nz)
    assert isinstance(opts.noise, dict)
    back = noise_from_mapping(opts.noise, robot.joint_names, list(robot.feet))
    for key, value in nz.as_dict().items():
        assert back.as_dict()[key] == value


def test_keywords_equal_options() -> None:
    """The keyword arguments of estimate_log build the same options (same estimate)."""
    robot = robot_named("talos")
    log = log_from_dict(make_log(robot, T=40), robot)
    kw = {"gain_internal": 20.0, "gain_external": 30.0, "classical": False, "noise": "standard"}
    a = estimate_log(robot, log, **kw)  # type: ignore[arg-type]
    b = estimate_log(robot, log, options=EstimateOptions(**kw))  # type: ignore[arg-type]
    c = estimate_log(robot, log, EstimateOptions(classical=False), noise="standard",
                     gain_internal=20.0, gain_external=30.0)  # fmt: skip
    assert sorted(a) == sorted(b) == sorted(c)
    for key in a:
        np.testing.assert_array_equal(a[key], b[key])
        np.testing.assert_array_equal(a[key], c[key])
    meta = json.loads(str(a["metadata"][()]))
    assert EstimateOptions.from_dict(meta["options"]) == EstimateOptions(**kw)  # type: ignore[arg-type]
    with pytest.raises(TypeError):
        estimate_log(robot, log, gains=1.0)
