"""External force estimation at known contact points (paper §V, eq. 15, 18-20).

* :func:`single_contact_force` — eq. 19: one unknown 3-D force, wherever it acts, is the force
  part of the external residual, ``f ≈ world_R_base r_ext,f``.
* :func:`contact_forces` — eq. 20: k contacts at known points; the stacked residuals
  ``[r_ext; r_int] = [[1 … 1]; [J_fb,1ᵀ … J_fb,kᵀ]] [w_1 … w_k]`` are solved by least squares
  (pseudo-inverse), for 3-D point forces or 6-D wrenches, with J_fb from the floating-base
  terms (eq. 9). The 6×3 block "1" of a point force maps it to the wrench ``[p × f; f]`` about
  F0's origin (the ``0X*_ref`` of eq. 18).
* :func:`classical_contact_forces` — eq. 15: the same on the classical residual of the
  virtual-joint model (8), ``r = [J_v,1ᵀ … J_v,kᵀ] f``.

Every solve reports its conditioning (condition number and smallest singular value of the
stacked matrix) and refuses a singular set-up (two contacts on one point, more unknowns than
independent equations, ...) with a one-line :class:`ContactResidualsError`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from contact_residuals.dynamics.floating_base import FloatingBaseTerms
from contact_residuals.dynamics.model import RobotModel
from contact_residuals.dynamics.spatial import quaternion_to_rotation, skew
from contact_residuals.dynamics.state import check_vector
from contact_residuals.dynamics.virtual_model import FixedBaseTerms, wrench_generalized_force
from contact_residuals.errors import ContactResidualsError

__all__ = [
    "SingleContactForce",
    "ContactForces",
    "ClassicalContactForces",
    "single_contact_force",
    "contact_forces",
    "classical_contact_forces",
    "contact_point_in_base",
    "DEFAULT_RCOND",
    "weighted_point_force",
]

Array = NDArray[np.float64]

#: Relative singular-value threshold below which a set-up is called singular.
DEFAULT_RCOND = 1e-8

ContactSpec = tuple[str, ArrayLike]


_vec = check_vector


def _world_R_base(base_quaternion: ArrayLike) -> Array:
    quat = _vec("base_quaternion", base_quaternion, 4)
    norm = float(np.linalg.norm(quat))
    if not 0.5 < norm < 1.5:
        raise ContactResidualsError(f"base_quaternion must be a unit (x, y, z, w), norm {norm:.3g}")
    return quaternion_to_rotation(quat / norm)


@dataclass(frozen=True)
class SingleContactForce:
    """Eq. 19: the single unknown contact force from the external residual.

    Attributes:
        force_base: r_ext,f, the force in F0 (3,), N.
        force_world: world_R_base r_ext,f (3,), N.
        moment_base: r_ext,m, its moment about F0's origin in F0 (3,), N·m.
        magnitude: |f|, N.
    """

    force_base: Array
    force_world: Array
    moment_base: Array
    magnitude: float


def single_contact_force(r_ext: ArrayLike, base_quaternion: ArrayLike) -> SingleContactForce:
    """Eq. 19: ``f_1 ≈ world_R_base r_ext,f`` for one unknown contact, point not needed.

    Args:
        r_ext: external residual (6,), [moment; force] in F0 about F0's origin (eq. 16-17).
        base_quaternion: world_R_base as (x, y, z, w).

    Returns:
        The force in F0 and in the world.
    """
    r = _vec("r_ext", r_ext, 6)
    world_R_base = _world_R_base(base_quaternion)
    force_base = r[3:].copy()
    return SingleContactForce(
        force_base=force_base,
        force_world=world_R_base @ force_base,
        moment_base=r[:3].copy(),
        magnitude=float(np.linalg.norm(force_base)),
    )


def contact_point_in_base(
    robot: RobotModel, body_R: Array, body_p: Array, frame: str, point_frame: ArrayLike
) -> tuple[int, Array]:
    """Moving body and F0 position of a point given in a URDF frame.

    Args:
        robot: the robot model.
        body_R, body_p: 0_R_i (n+1,3,3) and body origins (n+1,3) in F0 (FloatingBaseTerms).
        frame: URDF link or fixed frame name.
        point_frame: the point in that frame (3,), m.

    Returns:
        ``(body, point_F0)``.
    """
    fr = robot.frame(frame)
    p = _vec(f"contact point in {frame!r}", point_frame, 3)
    point_body = fr.body_R_frame @ p + fr.body_p_frame
    return fr.body, body_R[fr.body] @ point_body + body_p[fr.body]


def _conditioning(A: Array, what: str, rcond: float) -> tuple[Array, float, float, int]:
    rows, cols = A.shape
    if cols > rows:
        raise ContactResidualsError(
            f"{what}: {cols} unknowns but only {rows} equations; use fewer contacts"
        )
    U, s, Vt = np.linalg.svd(A, full_matrices=False)
    smax = float(s[0]) if s.size else 0.0
    smin = float(s[-1]) if s.size else 0.0
    rank = int(np.sum(s > rcond * max(smax, 1e-300)))
    if smax == 0.0 or rank < cols:
        raise ContactResidualsError(
            f"{what}: singular set-up (rank {rank} < {cols} unknowns, smallest singular value "
            f"{smin:.3g}); contacts on the same point or body, or more unknowns than "
            "independent equations"
        )
    return s, smax / smin, smin, rank


@dataclass(frozen=True)
class ContactForces:
    """Eq. 20: forces (or wrenches) at k known contact points.

    Attributes:
        frames: URDF frame of each contact.
        bodies: moving body of each contact (k,).
        points_base: contact points in F0 (k, 3).
        points_world: contact points in the world (k, 3) (base_position or origin at F0).
        forces_base: estimated forces in F0 (k, 3), N.
        forces_world: the same in the world frame (k, 3), N.
        moments_base: estimated moments about each contact point, in F0 (k, 3), N·m
            (zeros for 3-D point forces).
        moments_world: the same in the world frame (k, 3).
        residual_norm: ‖[r_ext; r_int] − A x‖ of the (weighted) fit.
        condition_number: σ_max/σ_min of the stacked matrix A (weighted).
        smallest_singular_value: σ_min.
        rank: numerical rank of A.
    """

    frames: tuple[str, ...]
    bodies: NDArray[np.int64]
    points_base: Array
    points_world: Array
    forces_base: Array
    forces_world: Array
    moments_base: Array
    moments_world: Array
    residual_norm: float
    condition_number: float
    smallest_singular_value: float
    rank: int


def _contact_pairs(contacts: Sequence[tuple[str, ArrayLike]]) -> list[tuple[str, ArrayLike]]:
    """The ``(frame name, point)`` pairs of ``contacts``, checked (one-line errors)."""
    try:
        contacts = list(contacts)
    except TypeError:
        raise ContactResidualsError(
            f"contacts must be a list of (frame, point) pairs, got {type(contacts).__name__}"
        ) from None
    if len(contacts) == 0:
        raise ContactResidualsError("contacts must list at least one (frame, point) pair")
    out = []
    for c, spec in enumerate(contacts):
        try:
            frame, point = spec
        except (TypeError, ValueError):
            raise ContactResidualsError(
                f"contact {c} must be a (frame name, point) pair, got {spec!r}"
            ) from None
        out.append((frame, point))
    return out


def _weights(weights: ArrayLike | None, size: int) -> Array:
    if weights is None:
        return np.ones(size)
    w = np.asarray(weights, dtype=float)
    if w.shape != (size,) or not np.all(np.isfinite(w)) or np.any(w <= 0):
        raise ContactResidualsError(f"weights must be {size} positive finite numbers")
    return w


def contact_forces(
    robot: RobotModel,
    terms: FloatingBaseTerms,
    r_int: ArrayLike,
    r_ext: ArrayLike,
    contacts: Sequence[ContactSpec],
    base_quaternion: ArrayLike = (0.0, 0.0, 0.0, 1.0),
    *,
    wrenches: bool = False,
    use_internal: bool = True,
    weights: ArrayLike | None = None,
    base_position: ArrayLike | None = None,
    rcond: float = DEFAULT_RCOND,
) -> ContactForces:
    """Eq. 20: least-squares forces at k known contact points from [r_ext; r_int].

    The stacked model is ``[r_ext; r_int] = Σ_c [X_c; J_fb,cᵀ X_c] w_c`` where, for a 3-D point
    force, ``X_c = [p_c×; 1]`` (6×3) maps the force to its wrench about F0's origin, and for a
    6-D wrench (moment about p_c, then force) ``X_c = [[1, p_c×]; [0, 1]]`` (6×6). The floating
    Jacobian transposed ``J_fb,cᵀ = J_0,cᵀ − Fᵀ I0c⁻¹`` (eq. 9) comes from ``terms``.

    Args:
        robot: the robot model.
        terms: :func:`~contact_residuals.dynamics.floating_base_terms` at the sample.
        r_int: internal residual (n,) (eq. 11-12).
        r_ext: external residual (6,), [moment; force] in F0 about F0's origin (eq. 16-17).
        contacts: ``(frame name, point in that frame)`` pairs.
        base_quaternion: world_R_base (x, y, z, w), for the world-frame outputs.
        wrenches: estimate 6-D wrenches instead of 3-D point forces.
        use_internal: stack r_int (eq. 20); False uses r_ext only (eq. 18-19 for k = 1).
        weights: optional positive weights of the 6 + n equations (e.g. 1/noise σ), as the
            paper suggests that the two residuals have different noise.
        base_position: world position of F0's origin for ``points_world`` (default 0).
        rcond: relative singular-value threshold of a singular set-up.

    Returns:
        The estimated forces/wrenches, their frames and the conditioning.

    Raises:
        ContactResidualsError: bad shapes, unknown frame, or a singular set-up.
    """
    n = robot.n
    ri = _vec("r_int", r_int, n)
    re = _vec("r_ext", r_ext, 6)
    pairs = _contact_pairs(contacts)
    world_R_base = _world_R_base(base_quaternion)
    p_world0 = np.zeros(3) if base_position is None else _vec("base_position", base_position, 3)
    m = 6 if wrenches else 3
    k = len(pairs)
    rows = 6 + (n if use_internal else 0)
    A = np.zeros((rows, m * k))
    G = np.linalg.solve(terms.I0c, terms.F).T  # Fᵀ I0c⁻¹ (I0c symmetric), (n, 6)
    frames, bodies, points = [], [], []
    for c, (frame, point) in enumerate(pairs):
        body, point_F0 = contact_point_in_base(robot, terms.body_R, terms.body_p, frame, point)
        if wrenches:
            X = np.eye(6)
            X[:3, 3:] = skew(point_F0)
        else:
            X = np.vstack([skew(point_F0), np.eye(3)])
        A[:6, m * c : m * (c + 1)] = X
        if use_internal:
            J0T = terms.joint_axes.T * terms.ancestors[body][:, None]
            A[6:, m * c : m * (c + 1)] = (J0T - G) @ X
        frames.append(str(frame))
        bodies.append(body)
        points.append(point_F0)
    b = np.concatenate([re, ri]) if use_internal else re
    w = _weights(weights, rows)
    Aw, bw = A * w[:, None], b * w
    what = f"contact force estimation ({k} {'wrenches' if wrenches else 'point forces'})"
    _, cond, smin, rank = _conditioning(Aw, what, rcond)
    x = np.asarray(np.linalg.lstsq(Aw, bw, rcond=None)[0], dtype=np.float64)
    res = float(np.linalg.norm(bw - Aw @ x))
    X = x.reshape(k, m)
    if wrenches:
        moments_base, forces_base = X[:, :3].copy(), X[:, 3:].copy()
    else:
        moments_base, forces_base = np.zeros((k, 3)), X.copy()
    pts = np.array(points)
    return ContactForces(
        frames=tuple(frames),
        bodies=np.array(bodies, dtype=np.int64),
        points_base=pts,
        points_world=pts @ world_R_base.T + p_world0,
        forces_base=forces_base,
        forces_world=forces_base @ world_R_base.T,
        moments_base=moments_base,
        moments_world=moments_base @ world_R_base.T,
        residual_norm=res,
        condition_number=cond,
        smallest_singular_value=smin,
        rank=rank,
    )


@dataclass(frozen=True)
class ClassicalContactForces:
    """Eq. 15: forces at known points from the classical residual of model (8).

    Attributes:
        frames: URDF frame of each contact.
        bodies: moving body of each contact (robot numbering, 0 = base) (k,).
        points_world: contact points in the world frame (k, 3).
        forces_world: estimated forces, world frame (k, 3), N.
        residual_norm: ‖r − [J_v,1ᵀ … J_v,kᵀ] f‖.
        condition_number: σ_max/σ_min of the stacked Jacobian transposes.
        smallest_singular_value: σ_min.
        rank: numerical rank.
    """

    frames: tuple[str, ...]
    bodies: NDArray[np.int64]
    points_world: Array
    forces_world: Array
    residual_norm: float
    condition_number: float
    smallest_singular_value: float
    rank: int


def _tree_body_pose(terms: FixedBaseTerms, body: int) -> tuple[Array, Array]:
    """world_R_body and the body origin in the world, from the joint transforms Xup."""
    ti = terms.tree_int
    chain = []
    i = body
    while i > 0:
        chain.append(i)
        i = int(ti[i, 0])
    R = np.eye(3)  # world_R_i
    p = np.zeros(3)
    for i in reversed(chain):
        X = terms.Xup[i]
        E = X[:3, :3]  # iE_λ: rotates λ coordinates into i coordinates
        r = _unskew(-E.T @ X[3:, :3])  # X[3:, :3] = −E r×, r: i's origin in λ
        p = p + R @ r
        R = R @ E.T
    return R, p


def _unskew(S: Array) -> Array:
    return np.array([S[2, 1], S[0, 2], S[1, 0]])


def classical_contact_forces(
    robot: RobotModel,
    terms: FixedBaseTerms,
    r_classical: ArrayLike,
    contacts: Sequence[ContactSpec],
    *,
    rcond: float = DEFAULT_RCOND,
) -> ClassicalContactForces:
    """Eq. 15: ``[f_1 … f_k] = [J_v,1ᵀ … J_v,kᵀ]^# r`` on the virtual-joint model (8).

    Args:
        robot: the floating-base robot.
        terms: :func:`~contact_residuals.dynamics.virtual_model.fixed_base_terms` of
            ``virtual_joint_model(robot)`` at the sample (its root frame is the world).
        r_classical: classical residual (n + 6,), virtual joints first (eq. 7).
        contacts: ``(frame name, point in that frame)`` pairs.
        rcond: relative singular-value threshold of a singular set-up.

    Returns:
        World-frame forces and the conditioning.
    """
    nv = robot.n + 6
    r = _vec("r_classical", r_classical, nv)
    if terms.Xup.shape[0] != nv + 1:
        raise ContactResidualsError(
            f"terms must belong to the virtual-joint model ({nv} coordinates), got "
            f"{terms.Xup.shape[0] - 1}"
        )
    pairs = _contact_pairs(contacts)
    k = len(pairs)
    A = np.zeros((nv, 3 * k))
    frames, bodies, points = [], [], []
    for c, (frame, point) in enumerate(pairs):
        fr = robot.frame(frame)
        p = _vec(f"contact point in {frame!r}", point, 3)
        point_body = fr.body_R_frame @ p + fr.body_p_frame
        tree_body = fr.body + 6
        world_R_body, world_p_body = _tree_body_pose(terms, tree_body)
        for axis in range(3):
            f_body = world_R_body[axis]  # world unit force e_axis in body coordinates
            wrench_body = np.concatenate([np.cross(point_body, f_body), f_body])
            A[:, 3 * c + axis] = wrench_generalized_force(terms, tree_body, wrench_body)
        frames.append(str(frame))
        bodies.append(fr.body)
        points.append(world_R_body @ point_body + world_p_body)
    _, cond, smin, rank = _conditioning(A, f"classical force estimation ({k} contacts)", rcond)
    x = np.asarray(np.linalg.lstsq(A, r, rcond=None)[0], dtype=np.float64)
    return ClassicalContactForces(
        frames=tuple(frames),
        bodies=np.array(bodies, dtype=np.int64),
        points_world=np.array(points),
        forces_world=x.reshape(k, 3),
        residual_norm=float(np.linalg.norm(r - A @ x)),
        condition_number=cond,
        smallest_singular_value=smin,
        rank=rank,
    )


def weighted_point_force(
    joint_axes: ArrayLike,
    G: ArrayLike,
    ancestors: ArrayLike,
    point_F0: ArrayLike,
    r_int: ArrayLike,
    r_ext: ArrayLike,
    noise_std: ArrayLike,
) -> tuple[Array, Array]:
    """Eq. 20 for one point force from both residuals, weighted by their noise.

    Solves ``[r_int; r_ext] = [J_fbᵀ X; X] f`` with ``X = [p×; 1]`` (6×3) and
    ``J_fbᵀ = mask ⊙ J_0ᵀ − Fᵀ I0c⁻¹`` (eq. 9) by least squares weighted by ``1/σ``;
    the covariance of the estimate is ``(Aᵀ Σ⁻¹ A)⁻¹`` (independent channel noise).

    Args:
        joint_axes: joint motion axes in F0, the columns of J_0 (6, n).
        G: Fᵀ I0c⁻¹ (n, 6).
        ancestors: mask of the joints that move the contact body (n,) bool.
        point_F0: contact point in F0 (3,).
        r_int: internal residual (n,); r_ext: external residual [moment; force] in F0 (6,).
        noise_std: noise std of the n + 6 residual channels (r_int, then r_ext), > 0.

    Returns:
        ``(force_F0 (3,), covariance_F0 (3, 3))``.
    """
    S = np.asarray(joint_axes, dtype=float)
    n = S.shape[1]
    p = _vec("point_F0", point_F0, 3)
    X = np.vstack([skew(p), np.eye(3)])
    mask = np.asarray(ancestors, dtype=bool).reshape(n)
    JT = S.T * mask[:, None] - np.asarray(G, dtype=float)
    A = np.vstack([JT @ X, X])
    b = np.concatenate([_vec("r_int", r_int, n), _vec("r_ext", r_ext, 6)])
    sigma = _vec("noise_std", noise_std, n + 6)
    if np.any(sigma <= 0):
        raise ContactResidualsError("noise_std must be positive")
    Aw, bw = A / sigma[:, None], b / sigma
    N = Aw.T @ Aw
    try:
        cov = np.linalg.inv(N)
    except np.linalg.LinAlgError:  # a point on a body moved by < 3 joints of a fixed base
        cov = np.linalg.pinv(N)
    f = cov @ (Aw.T @ bw)
    return f, cov
