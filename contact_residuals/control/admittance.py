"""Joint admittance driven by a residual (paper §IV, eq. 14, Figs. 5-6).

The paper's law is

    q̇_d = K_a τ̂_c,   q_d = q + q̇_d T                                          (14)

with K_a a diagonal gain matrix, T the control period and τ̂_c the estimated joint torques of
the unknown contacts: the classical residual r of the virtual-joint model (eq. 7-8) or the
internal residual r_int (eq. 11). The robot then yields along the torques it feels.

**Which q.** With the measured q, ``q_d = q + q̇_d T`` hands the PD a set-point that is only
``K_a r T`` (≈ 1e-4 rad) away from where the robot already is: the PD loses its position
stiffness, becomes a pure damper, and the joints go wherever the unknown force (and any model
error) pushes them, whatever the residual says. The two residuals would then hardly differ, and
measurement noise on q would enter the set-point directly. :class:`JointAdmittance` therefore
integrates the set-point, ``q_d ← q_d + q̇_d T`` (``reference="integrated"``, the default): the
PD keeps its stiffness around a reference that moves at exactly ``K_a r``, so when the PD tracks
(q ≈ q_d) it is eq. 14, the motion is the one the residual commands, and it stays where it got
to when the force is gone. ``reference="measured"`` is the paper's literal form.

Saturations keep a large push harmless: the commanded velocity per joint (``max_velocity``),
the offset from the nominal posture (``max_offset``) and the URDF limits less a margin.

The closed loop runs through the simulator's step hook (:func:`admittance_hook`): the chosen
observer is updated online from the *measured* sample only, and its residual drives the law.
:func:`run_admittance_experiment` runs the paper's press on the shoulders; :func:`report_section`
produces Figs. 5-6 and the displacement figure for the demo report.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from contact_residuals.dynamics.model import RobotModel
from contact_residuals.dynamics.state import RobotState
from contact_residuals.errors import ContactResidualsError
from contact_residuals.observers.classical import ClassicalResidualObserver
from contact_residuals.observers.residual import ResidualObserver

Array = NDArray[np.float64]

__all__ = ["JointAdmittance", "AdmittanceHook", "admittance_hook"]

RESIDUALS = ("internal", "classical")


def _per_joint(name: str, value: float | ArrayLike, n: int, *, positive: bool = False) -> Array:
    """A scalar or (n,) parameter as a finite (n,) vector (one-line error otherwise)."""
    a = np.asarray(value, dtype=float)
    if a.ndim == 0:
        a = np.full(n, float(a))
    if a.shape != (n,):
        raise ContactResidualsError(f"{name} must be a scalar or have shape ({n},), got {a.shape}")
    if np.any(np.isnan(a)):
        raise ContactResidualsError(f"{name} contains NaN")
    if positive and np.any(a <= 0):
        raise ContactResidualsError(f"{name} must be > 0")
    if not positive and np.any(a < 0):
        raise ContactResidualsError(f"{name} must be >= 0")
    return a


# ---------------------------------------------------------------------------- the law (eq. 14)
class JointAdmittance:
    """Joint admittance of eq. 14 with velocity, offset and joint-limit saturation.

    Each call of :meth:`command` computes ``q̇_d = sat_v(K_a r)`` and
    ``q_d = sat_q(q_ref + q̇_d T)``, where ``q_ref`` is the previous set-point (integrated,
    default) or the measured q (the paper's literal form), ``sat_v`` clips each joint to
    ``±max_velocity`` and ``sat_q`` clips ``q_d − q_nominal`` to ``±max_offset`` and ``q_d`` to
    ``[lower + limit_margin, upper − limit_margin]`` (widened to contain ``q_nominal`` when the
    nominal posture is itself closer to a limit than the margin).

    Args:
        robot: the robot (joint order and URDF limits).
        gain: K_a, the diagonal of the admittance gain, scalar or (n,), rad/(N·m·s) (m/(N·s)
            for prismatic joints). Zero freezes a joint.
        dt: the control period T (s).
        max_velocity: saturation of |q̇_d| per joint, scalar or (n,), rad/s.
        max_offset: saturation of |q_d − q_nominal| per joint, scalar or (n,), rad.
        q_nominal: the nominal posture (n,) (default: ``robot.reference_posture()``); the
            integrated set-point starts there.
        limit_margin: distance kept from the URDF limits, scalar or (n,), rad.
        deadband: residual magnitude below which a joint is not moved, scalar or (n,), N·m
            (soft: ``sign(r) max(|r| − deadband, 0)``); 0 by default.
        reference: ``"integrated"`` (``q_d ← q_d + q̇_d T``) or ``"measured"``
            (``q_d = q + q̇_d T``, eq. 14 literally); see the module docstring.

    Example:
        >>> adm = JointAdmittance(robot, gain=0.05, dt=1e-3, max_velocity=0.5, max_offset=0.5)
        >>> q_d = adm.command(q, r_int)
    """

    def __init__(
        self,
        robot: RobotModel,
        gain: float | ArrayLike,
        dt: float,
        max_velocity: float | ArrayLike = 0.5,
        max_offset: float | ArrayLike = 0.5,
        q_nominal: ArrayLike | None = None,
        limit_margin: float | ArrayLike = 0.05,
        *,
        deadband: float | ArrayLike = 0.0,
        reference: str = "integrated",
    ) -> None:
        if not (math.isfinite(dt) and dt > 0):
            raise ContactResidualsError(f"dt must be positive, got {dt}")
        if reference not in ("integrated", "measured"):
            raise ContactResidualsError(
                f"reference must be 'integrated' or 'measured', got {reference!r}"
            )
        n = robot.n
        self.robot = robot
        self.n = n
        self.dt = float(dt)
        self.gain = _per_joint("gain", gain, n)
        self.max_velocity = _per_joint("max_velocity", max_velocity, n)
        self.max_offset = _per_joint("max_offset", max_offset, n)
        self.limit_margin = _per_joint("limit_margin", limit_margin, n)
        self.deadband = _per_joint("deadband", deadband, n)
        self.reference = reference
        q_nom = robot.reference_posture() if q_nominal is None else np.asarray(q_nominal, float)
        if q_nom.shape != (n,) or not np.all(np.isfinite(q_nom)):
            raise ContactResidualsError(f"q_nominal must be a finite vector of shape ({n},)")
        self.q_nominal = q_nom.copy()
        lo = np.asarray(robot.lower_limit, dtype=float) + self.limit_margin
        hi = np.asarray(robot.upper_limit, dtype=float) - self.limit_margin
        lo = np.where(np.isfinite(lo), lo, -np.inf)
        hi = np.where(np.isfinite(hi), hi, np.inf)
        # The nominal posture is always admissible (Talos's half-sitting is within 0.05 rad of
        # some limits): the box never pulls a joint away from it.
        self.lower = np.minimum(np.maximum(lo, self.q_nominal - self.max_offset), self.q_nominal)
        self.upper = np.maximum(np.minimum(hi, self.q_nominal + self.max_offset), self.q_nominal)
        self.q_desired = self.q_nominal.copy()
        self.dq_desired = np.zeros(n)

    def reset(self, q_desired: ArrayLike | None = None) -> None:
        """Restart the integrated set-point at ``q_desired`` (default: the nominal posture)."""
        q0 = self.q_nominal if q_desired is None else np.asarray(q_desired, dtype=float)
        if q0.shape != (self.n,) or not np.all(np.isfinite(q0)):
            raise ContactResidualsError(f"q_desired must be a finite vector of shape ({self.n},)")
        self.q_desired = np.clip(q0, self.lower, self.upper)
        self.dq_desired = np.zeros(self.n)

    def velocity(self, r: ArrayLike) -> Array:
        """The saturated commanded velocity ``q̇_d = sat_v(K_a r)`` (n,) of eq. 14."""
        rv = np.asarray(r, dtype=float)
        if rv.shape != (self.n,) or not np.all(np.isfinite(rv)):
            raise ContactResidualsError(f"residual must be a finite vector of shape ({self.n},)")
        if np.any(self.deadband > 0):
            rv = np.sign(rv) * np.maximum(np.abs(rv) - self.deadband, 0.0)
        return np.clip(self.gain * rv, -self.max_velocity, self.max_velocity)

    def command(self, q: ArrayLike, r: ArrayLike) -> Array:
        """One step of eq. 14: the new PD set-point q_d (n,).

        Args:
            q: measured joint positions (n,) (the reference of ``reference="measured"``).
            r: estimated joint torques of the unknown contacts (n,): r_int or the joint part
                of the classical residual.

        Returns:
            q_d (n,), a copy, within the offset and joint-limit bounds.
        """
        dq_d = self.velocity(r)
        if self.reference == "measured":
            q = np.asarray(q, dtype=float)
            if q.shape != (self.n,) or not np.all(np.isfinite(q)):
                raise ContactResidualsError(f"q must be a finite vector of shape ({self.n},)")
            base = q
        else:
            base = self.q_desired
        self.dq_desired = dq_d
        self.q_desired = np.clip(base + dq_d * self.dt, self.lower, self.upper)
        return self.q_desired.copy()


# ---------------------------------------------------------------------------- simulator hook
class AdmittanceHook:
    """Step hook (``hook(sim, sample) -> q_d``) closing the loop residual → eq. 14 → PD.

    At control step k the simulator's sample holds the measured state at t_k and the motor
    torques and F/T wrenches of the previous interval [t_{k−1}, t_k). The observers' "previous"
    hold mode expects, at the update of sample j, the torques and wrenches held over
    [t_j, t_{j+1}); so the hook updates the observer with the *previous* sample's state and the
    interval's torques and wrenches. The residual is then exactly the one the offline observer
    computes on the log, one control period (1 ms) late. Only measured data reach the observer
    (never the simulator's truth).

    Attributes:
        times: (steps,) time of each residual sample recorded (when ``record``).
        residuals: recorded residual rows (n,) (the joint part for the classical residual).
        q_desired: recorded set-points (n,).
    """

    def __init__(
        self,
        robot: RobotModel,
        admittance: JointAdmittance,
        residual: str = "internal",
        *,
        dt: float | None = None,
        gain_internal: float | ArrayLike = 50.0,
        gain_external: float | ArrayLike = 50.0,
        gain_classical: float | ArrayLike = 50.0,
        start: float = 0.0,
        record: bool = True,
    ) -> None:
        if residual not in RESIDUALS:
            raise ContactResidualsError(
                f"residual must be 'internal' or 'classical', got {residual!r}"
            )
        self.robot = robot
        self.admittance = admittance
        self.residual = residual
        dt = admittance.dt if dt is None else float(dt)
        self._internal: ResidualObserver | None = None
        self._classical: ClassicalResidualObserver | None = None
        self.observer: ResidualObserver | ClassicalResidualObserver
        if residual == "internal":
            self.observer = self._internal = ResidualObserver(
                robot,
                dt,
                gain_internal,
                gain_external,
                ft_frames=robot.feet,
                torque_hold="previous",
                wrench_hold="previous",
            )
        else:
            self.observer = self._classical = ClassicalResidualObserver(
                robot,
                dt,
                gain_classical,
                ft_frames=robot.feet,
                torque_hold="previous",
                wrench_hold="previous",
            )
        self.start = float(start)
        self.record = record
        self.times: list[float] = []
        self.residuals: list[Array] = []
        self.q_desired: list[Array] = []
        self._prev: tuple[RobotState, float] | None = None
        self._started = False

    def reset(self) -> None:
        """Forget the observer's and the recorder's history (the admittance is not reset)."""
        self.observer.reset()
        self.times.clear()
        self.residuals.clear()
        self.q_desired.clear()
        self._prev = None
        self._started = False

    @staticmethod
    def _state(sample: dict[str, Array]) -> RobotState:
        return RobotState(
            sample["q"],
            sample["dq"],
            sample["base_quaternion"],
            sample["base_angular_velocity"],
            sample["base_linear_velocity"],
            sample["base_position"],
        )

    def __call__(self, sim: Any, sample: dict[str, Array]) -> Array | None:
        """Update the observer with sample k − 1 and return the new set-point (None at k = 0)."""
        state = self._state(sample)
        t = float(sample["time"])
        if not self._started:
            # The admittance starts from the PD's current set-point.
            self.admittance.reset(np.asarray(sim.q_desired, dtype=float))
            self._started = True
        if self._prev is None:
            self._prev = (state, t)
            return None
        prev, t_prev = self._prev
        wrenches = (sample["prev_ft_force"], sample["prev_ft_moment"])
        tau = sample["prev_tau_motor"]
        if self._internal is not None:
            r = self._internal.update(prev, tau, wrenches, t=t_prev).r_int
        else:
            assert self._classical is not None
            rv = self._classical.update(prev, tau, wrenches, t=t_prev)
            r = rv[rv.shape[0] - self.robot.n :]
        self._prev = (state, t)
        r = np.array(r)
        if t_prev < self.start:
            r[:] = 0.0
        q_d = self.admittance.command(state.q, r)
        if self.record:
            self.times.append(t_prev)
            self.residuals.append(r)
            self.q_desired.append(q_d)
        return q_d

    def history(self) -> dict[str, Array]:
        """The recorded ``time`` (T,), ``residual`` (T, n) and ``q_desired`` (T, n)."""
        n = self.robot.n
        return {
            "time": np.asarray(self.times, dtype=float),
            "residual": np.asarray(self.residuals, dtype=float).reshape(-1, n),
            "q_desired": np.asarray(self.q_desired, dtype=float).reshape(-1, n),
        }


def admittance_hook(
    robot: RobotModel,
    admittance: JointAdmittance,
    residual: str = "internal",
    *,
    dt: float | None = None,
    gain_internal: float | ArrayLike = 50.0,
    gain_external: float | ArrayLike = 50.0,
    gain_classical: float | ArrayLike = 50.0,
    record: bool = True,
) -> AdmittanceHook:
    """A simulator step hook running an observer online and the admittance of eq. 14.

    Args:
        robot: the robot (the estimator's model, same URDF as the simulator's).
        admittance: the law (its ``q_nominal`` should be the PD's standing set-point).
        residual: ``"internal"`` (r_int, eq. 11) or ``"classical"`` (eq. 7 on the virtual
            model (8); its joint part drives the law, the 6 virtual joints are dropped).
        dt: observer period (default: the admittance's T).
        gain_internal, gain_external: gains of :class:`ResidualObserver`, 1/s.
        gain_classical: gain of :class:`ClassicalResidualObserver`, 1/s.
        record: keep the residual and set-point history (:meth:`AdmittanceHook.history`).

    Returns:
        The hook, for ``Simulator(scenario, hook=...)`` or ``simulate(..., hook=...)``.
    """
    return AdmittanceHook(
        robot,
        admittance,
        residual,
        dt=dt,
        gain_internal=gain_internal,
        gain_external=gain_external,
        gain_classical=gain_classical,
        record=record,
    )
