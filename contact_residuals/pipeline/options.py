"""The estimate options: one typed, serialisable object shared by the ``estimate`` and
``batch`` commands, :func:`~contact_residuals.pipeline.estimation.estimate_log`,
:func:`~contact_residuals.pipeline.estimation.estimate_chunks` and each Dask task.

Adding an option (e.g. ``smooth: bool = False``):

1. one line in :class:`EstimateOptions` (name, type, default, its ``#:`` comment), and one in
   :data:`CHOICES` if its values are a closed set of strings (a bool or number needs a line
   in ``__post_init__`` only to be validated beyond its type);
2. one ``add_argument`` in ``cli._add_estimate_options`` with ``dest`` = the field's name and
   ``default=None`` (``commands.estimate_options`` picks it up by name; ``estimate`` and
   ``batch`` both get it);
3. its use in :func:`~contact_residuals.pipeline.estimation.estimate_log` (``opts.smooth``),
   and in :attr:`EstimateOptions.streamable` if a bag can then no longer stream.

``to_dict`` / ``from_dict``, the JSON forms, the keyword arguments of ``estimate_log``, the
estimate's metadata (``options``) and :meth:`digest` (the batch's "options changed" test)
follow the fields by themselves. The joint friction model stays a separate argument of the
estimators: it is part of the robot model, not a setting.
"""

from __future__ import annotations

import hashlib
import json
import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass, fields, replace
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from contact_residuals.errors import ContactResidualsError

__all__ = ["CHOICES", "EstimateOptions"]

#: Closed value sets of the string fields (None is always allowed where the default is None).
CHOICES: dict[str, tuple[str, ...]] = {
    "observer": ("first-order", "kalman", "kalman-steady"),
    "calibration": ("noise", "window"),
    "base_state": ("auto", "given", "imu"),
    "torque_hold": ("previous", "trapezoid"),
    "wrench_hold": ("previous", "trapezoid"),
    "clock": ("auto", "regular", "stamps"),  # io.clock.CLOCK_MODES
}

Gain = float | tuple[float, ...]


@dataclass(frozen=True)
class EstimateOptions:
    """How a log is turned into an estimate (DESIGN.md "Command line", ``estimate`` options).

    Gains are a number or a tuple (per joint / per wrench channel); arrays and lists given to
    the constructor are stored as tuples, so that the object is immutable, comparable and
    serialisable. Every value is validated at construction (one-line
    :class:`~contact_residuals.errors.ContactResidualsError`).
    """

    #: K_int (1/s): one value or one per joint
    gain_internal: Gain = 50.0
    #: K_ext (1/s): one value or 6 ([moment; force] channels)
    gain_external: Gain = 50.0
    #: gain of the classical residual (default: gain_internal when a scalar, else 50)
    gain_classical: Gain | None = None
    #: also compute the classical residual on the virtual-joint model (8), O(n²) per sample
    classical: bool = True
    #: detect and localize a single unknown contact (§VI)
    localize: bool = False
    #: "first-order", "kalman", "kalman-steady"; None: kalman with a noise model, else first-order
    observer: str | None = None
    #: sensor noise: "standard", a TOML path, or the levels as a mapping (SensorNoise.as_dict)
    noise: str | Mapping[str, Any] | None = None
    #: detection thresholds from the propagated noise ("noise") or the log's first second
    calibration: str = "noise"
    #: "auto" (estimated when the log has none), "given", "imu"
    base_state: str = "auto"
    #: how tau_motor acts between samples; None: from the log's metadata
    torque_hold: str | None = None
    #: the same for the F/T wrenches; None: as torque_hold
    wrench_hold: str | None = None
    #: seconds at the log's start not evaluated for contacts; None: 0.2 s on an estimated base
    settle_s: float | None = None
    #: two-sided estimate: the Kalman observer's states smoothed over the whole log (RTS)
    smooth: bool = False
    #: smooth with this fixed lag (s) instead (a bag then streams, memory bounded)
    smooth_lag: float | None = None
    #: fit the constant payload held at this URDF frame (metadata "payload"; fixed base)
    payload_frame: str | None = None
    #: sample times of an npz / CSV log's rows: "auto" (the clock model decides, io.clock),
    #: "regular" or "stamps"; a bag takes its mapping's
    clock: str = "auto"

    def __post_init__(self) -> None:
        for name in ("gain_internal", "gain_external", "gain_classical"):
            value = getattr(self, name)
            if value is not None:
                object.__setattr__(self, name, _gain(value, name))
        for name in ("classical", "localize", "smooth"):
            value = getattr(self, name)
            if not isinstance(value, (bool, np.bool_)):
                raise ContactResidualsError(f"option {name} must be true or false, got {value!r}")
            object.__setattr__(self, name, bool(value))
        for name, allowed in CHOICES.items():
            value = getattr(self, name)
            default = _FIELD_DEFAULTS[name]
            if value is None and default is None:
                continue
            if value not in allowed:
                raise ContactResidualsError(
                    f"option {name} must be one of {', '.join(allowed)}, got {value!r}"
                )
        if self.noise is not None and not isinstance(self.noise, (str, Mapping)):
            from contact_residuals.observers.noise import SensorNoise

            if not isinstance(self.noise, SensorNoise):
                raise ContactResidualsError(
                    "option noise must be 'standard', a TOML path or a mapping of levels"
                )
            object.__setattr__(self, "noise", self.noise.as_dict())
        if isinstance(self.noise, str) and not self.noise:
            raise ContactResidualsError("option noise must not be empty")
        if self.settle_s is not None:
            s = self.settle_s
            if isinstance(s, bool) or not isinstance(s, (int, float)) or not math.isfinite(s):
                raise ContactResidualsError(f"option settle_s must be a number, got {s!r}")
            if s < 0:
                raise ContactResidualsError(f"option settle_s must be >= 0, got {s}")
            object.__setattr__(self, "settle_s", float(s))
        if self.smooth_lag is not None:
            lag = self.smooth_lag
            if isinstance(lag, bool) or not isinstance(lag, (int, float)) or not math.isfinite(lag):
                raise ContactResidualsError(f"option smooth_lag must be a number, got {lag!r}")
            if lag <= 0:
                raise ContactResidualsError(f"option smooth_lag must be > 0 s, got {lag}")
            if self.smooth:
                raise ContactResidualsError("options smooth and smooth_lag exclude each other")
            object.__setattr__(self, "smooth_lag", float(lag))
        if self.payload_frame is not None and (
            not isinstance(self.payload_frame, str) or not self.payload_frame
        ):
            raise ContactResidualsError("option payload_frame must be a frame name")
        if self.two_sided and self.observer not in (None, "kalman"):
            raise ContactResidualsError(
                f"smoothing needs the kalman observer (its state model), not {self.observer!r}"
            )

    # ------------------------------------------------------------------ derived settings
    @property
    def two_sided(self) -> bool:
        """True when the estimate is smoothed (:attr:`smooth` or :attr:`smooth_lag`)."""
        return self.smooth or self.smooth_lag is not None

    @property
    def observer_kind(self) -> str:
        """The observer that runs: :attr:`observer`, else "kalman" with a noise model or when
        smoothing (the smoother runs on its states)."""
        kalman = self.noise is not None or self.two_sided
        return self.observer or ("kalman" if kalman else "first-order")

    @property
    def classical_gain(self) -> Gain:
        """The classical residual's gain (:attr:`gain_classical` or its default)."""
        if self.gain_classical is not None:
            return self.gain_classical
        return self.gain_internal if isinstance(self.gain_internal, float) else 50.0

    @property
    def streamable(self) -> bool:
        """True when a log can be estimated chunk by chunk (memory of one chunk): the
        first-order residuals on the given base state, without localization (the Kalman
        gains and the detection thresholds come from the whole log's noise)."""
        fixed_lag = self.smooth_lag is not None  # the Kalman observer smoothed chunk by chunk
        return not (
            self.localize
            or (self.noise is not None and not fixed_lag)
            or (self.observer_kind.startswith("kalman") and not fixed_lag)
            or self.base_state == "imu"
            or self.smooth
            or self.payload_frame is not None  # a fit over the whole log
        )

    # ------------------------------------------------------------------ serialisation
    def to_dict(self) -> dict[str, Any]:
        """Field → JSON-compatible value (tuples as lists)."""
        return {k: _plain(v) for k, v in asdict(self).items()}

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> EstimateOptions:
        """The options of a mapping (missing keys take their defaults).

        Raises:
            ContactResidualsError: an unknown key or an invalid value.
        """
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ContactResidualsError(f"unknown estimate option {unknown[0]!r}")
        return cls(**dict(data))

    def to_json(self) -> str:
        """Canonical JSON (sorted keys)."""
        return json.dumps(self.to_dict(), sort_keys=True, separators=(",", ":"))

    @classmethod
    def from_json(cls, text: str) -> EstimateOptions:
        """The options of :meth:`to_json`'s text."""
        try:
            data = json.loads(text)
        except json.JSONDecodeError as exc:
            raise ContactResidualsError(f"estimate options: invalid JSON ({exc.msg})") from None
        if not isinstance(data, dict):
            raise ContactResidualsError("estimate options: expected a JSON object")
        return cls.from_dict(data)

    def digest(self) -> str:
        """SHA-256 of :meth:`to_json` (hex): equal options, equal digests."""
        return hashlib.sha256(self.to_json().encode()).hexdigest()

    def replace(self, **changes: Any) -> EstimateOptions:
        """A copy with some fields changed (validated)."""
        return replace(self, **changes)


_FIELD_DEFAULTS: dict[str, Any] = {f.name: f.default for f in fields(EstimateOptions)}


def _gain(value: ArrayLike, name: str) -> Gain:
    try:
        g = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ContactResidualsError(f"option {name} must be numeric, got {value!r}") from None
    if g.ndim > 1 or g.size == 0:
        raise ContactResidualsError(f"option {name} must be a number or a list of numbers")
    if not np.all(np.isfinite(g)) or np.any(g <= 0):
        raise ContactResidualsError(f"option {name} gains must be positive and finite")
    return float(g) if g.ndim == 0 else tuple(float(x) for x in g)


def _plain(value: Any) -> Any:
    if isinstance(value, tuple):
        return [_plain(v) for v in value]
    if isinstance(value, Mapping):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, np.ndarray):
        return value.tolist()
    return value
