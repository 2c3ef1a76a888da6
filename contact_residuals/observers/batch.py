"""Residuals over whole arrays of samples (logs): one compiled loop per chunk for the
internal + external residuals and for the classical one, same results as calling
``update`` sample by sample.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from numba import njit
from numpy.typing import ArrayLike, NDArray

from contact_residuals.dynamics.virtual_model import (
    virtual_coordinates_kernel,
)
from contact_residuals.errors import ContactResidualsError
from contact_residuals.observers.classical import ClassicalResidualObserver, classical_step_kernel
from contact_residuals.observers.momentum_filter import BAD_FT, BAD_SIZE, BAD_TIME, OK, S_R
from contact_residuals.observers.residual import ResidualObserver, observer_step_kernel

Array = NDArray[np.float64]

__all__ = ["run_observers"]


@njit(cache=True)
def _run_batch(ci, cf, time, q, dq, base, tau, ftf, ftm, st, work, r_out, k0, k1):  # type: ignore[no-untyped-def]
    """Internal + external residuals for samples k0..k1−1.

    Returns −1, or the index of the first bad sample (status in ``st`` is not updated)."""
    for k in range(k0, k1):
        status = observer_step_kernel(
            ci, cf, q[k], dq[k], base[k], tau[k], ftf[k], ftm[k], time[k], st, work
        )
        if status != OK:
            return k * 8 + status
        r_out[k] = st[S_R]
    return -1


@njit(cache=True)
def _run_classical_batch(  # type: ignore[no-untyped-def]
    ti,
    tf,
    ftb,
    ftX,
    fric,
    offset,
    time,
    q,
    dq,
    quat,
    w0,
    vl0,
    pos,
    tau,
    ftf,
    ftm,
    st,
    work,
    out,
    qv,
    dqv,
    r_out,
    k0,
    k1,
):
    """Classical residual for samples k0..k1−1; returns the first bad sample or −1."""
    for k in range(k0, k1):
        dt = time[k] - time[k - 1] if k > 0 else 1.0
        if offset == 6:
            virtual_coordinates_kernel(quat[k], pos[k], w0[k], vl0[k], q[k], dq[k], qv, dqv)
        else:
            qv[:] = q[k]
            dqv[:] = dq[k]
        status = classical_step_kernel(
            ti, tf, ftb, ftX, fric, offset, qv, dqv, tau[k], ftf[k], ftm[k], dt, st, work, out
        )
        if status:
            return k
        r_out[k] = st[S_R]
    return -1


def run_observers(
    observer: ResidualObserver | ClassicalResidualObserver,
    time: Array,
    q: Array,
    dq: Array,
    base_quaternion: Array,
    base_angular_velocity: Array,
    base_linear_velocity: Array,
    tau_motor: Array,
    ft_force: Array,
    ft_moment: Array,
    base_position: Array | None = None,
    chunk: int = 0,
    progress: Callable[[int], object] | None = None,
    resume: bool = False,
) -> Array:
    """Run an observer over arrays of T samples in compiled code (batch mode).

    The observer is reset first; the first sample is its warm start. With ``resume`` it is not
    reset and sample 0 must be the last sample of the previous call (it only gives dt; its
    output row is zero), so a long log can be run in consecutive overlapping chunks. Arrays
    are in the robot's joint order; F/T arrays are (T, k, 3) in the observer's ``ft_frames``
    order;
    times must increase strictly (the log reader checks it).

    Args:
        observer: the observer to run.
        time: timestamps (T,), s.
        q, dq, tau_motor: (T, n).
        base_quaternion: (T, 4) (x, y, z, w).
        base_angular_velocity, base_linear_velocity: (T, 3) in F0.
        ft_force, ft_moment: (T, k, 3) in the sensor frames.
        base_position: (T, 3) world, optional (the classical virtual coordinates use it).
        chunk: samples per compiled call (0: all), for progress reporting.
        progress: called with the number of samples done after each chunk.
        resume: continue from the previous call (see above).

    Returns:
        (T, n + 6) ``[r_int | r_ext]`` for a :class:`ResidualObserver` (r_ext as
        [moment; force] in F0), or (T, nv) for a :class:`ClassicalResidualObserver`.
    """
    if not resume:
        observer.reset()
    T = int(np.shape(time)[0])

    def c(a: ArrayLike) -> Array:
        return np.ascontiguousarray(a, dtype=float)

    time_, q_, dq_, tau_ = c(time), c(q), c(dq), c(tau_motor)
    quat, w0, vl0 = c(base_quaternion), c(base_angular_velocity), c(base_linear_velocity)
    ftf, ftm = c(ft_force), c(ft_moment)
    pos = c(base_position) if base_position is not None else np.zeros((T, 3))
    base = np.ascontiguousarray(np.concatenate([quat, w0, vl0], axis=1))
    if base.shape != (T, 10):
        raise ContactResidualsError("base arrays must be (T, 4), (T, 3) and (T, 3)")
    norms = np.linalg.norm(quat, axis=1)
    off = np.abs(norms - 1.0) > 1e-3
    if np.any(off):
        raise ContactResidualsError(
            f"base_quaternion must have unit norm (sample {int(np.argmax(off))})"
        )
    base[:, :4] /= norms[:, None]
    k_ft = observer.sensors.k
    if ftf.shape != (T, k_ft, 3) or ftm.shape != (T, k_ft, 3):
        raise ContactResidualsError(f"ft_force and ft_moment must have shape ({T}, {k_ft}, 3)")
    ftf, ftm = observer.sensors.corrected(ftf, ftm)  # calibrated sensor offsets
    ftf, ftm = np.ascontiguousarray(ftf), np.ascontiguousarray(ftm)
    step = chunk if chunk > 0 else max(T, 1)
    if isinstance(observer, ResidualObserver):
        r_out = np.zeros((T, observer.n + 6))
    else:
        r_out = np.zeros((T, observer.nv))
    for k0 in range(1 if resume else 0, T, step):
        k1 = min(T, k0 + step)
        if isinstance(observer, ResidualObserver):
            bad = _run_batch(
                observer._ci,
                observer._cf,
                time_,
                q_,
                dq_,
                base,
                tau_,
                ftf,
                ftm,
                observer._st,
                observer._work,
                r_out,
                k0,
                k1,
            )
        else:
            bad = _run_classical_batch(
                observer._ti,
                observer._tf,
                observer.sensors.bodies,
                observer.sensors.body_X_sensor,
                observer._fric,
                observer.offset,
                time_,
                q_,
                dq_,
                quat,
                w0,
                vl0,
                pos,
                tau_,
                ftf,
                ftm,
                observer._st,
                observer._work,
                observer._out,
                observer._qv,
                observer._dqv,
                r_out,
                k0,
                k1,
            )
        if bad >= 0:
            if isinstance(observer, ResidualObserver):
                sample, status = divmod(bad, 8)
                what = {
                    BAD_TIME: "timestamps must increase strictly",
                    BAD_SIZE: "joint arrays have the wrong size",
                    BAD_FT: "F/T arrays have the wrong shape",
                }.get(status, "non-finite input (NaN or Inf)")
                raise ContactResidualsError(f"{what} at sample {sample}")
            raise ContactResidualsError(f"non-finite input (NaN or Inf) at sample {bad}")
        if progress is not None:
            progress(k1 - k0)
    if T and isinstance(observer, ClassicalResidualObserver):
        observer._t_prev = float(time_[-1])
    return r_out
