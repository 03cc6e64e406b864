"""
Identify the machine from its own free motion: payload, friction and effort offsets.

ROS-free (docs/method.md, section 23). The drives' efforts of free motion are linear in
the parameters (Eq. I1):

    e_i = A_i(q, q', q''; π) + F_c,i s(L'_i) + F_v,i L'_i + e0_i,
    A(q, q', q''; π) = A_0(q, q', q'') + Y_π(q, q', q'') π

with π the platform's inertial parameters as carried (its mass m, first moments m c
and, with ``inertia``, the six components of its inertia tensor about c, platform axes)
and A_0 what the links alone need. The regressor is exact, not sampled: each column of
Y_π is the solver's answer for a unit parameter (:func:`regressor`, the differences of
two batch solves with everything else fixed; the Newton-Euler loads are linear in
(m, m c, I_c)), and the friction and offset columns are s(L'_i), L'_i and 1 on actuator
i's rows. :func:`fit` solves the stacked system by least squares on scaled columns,
with each parameter's standard error, the condition number, the RMS residual per
actuator and a held-out check; a regressor the motion does not excite is refused,
naming the parameters it cannot tell apart (:class:`NotExcited`).
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, Sequence

import numpy as np

from rps_force_monitor.core.leg_dynamics import friction_force
from rps_force_monitor.core.mechanism import Mechanism
from rps_force_monitor.core.screws import FloatArray
from rps_force_monitor.errors import RpsForceMonitorError
from rps_force_monitor.params.records import MechanismConfig
from rps_force_monitor.params.validation import inertia_matrix

__all__ = ['CONDITION_LIMIT', 'Fit', 'MIN_SAMPLES', 'MotionSamples', 'NotExcited', 'fit',
           'parameter_names', 'physical_inertia', 'regressor', 'smooth']

# Above this condition number of the column-scaled regressor the fit is refused: a
# parameter the motion does not excite would take any value the noise gives it.
CONDITION_LIMIT = 1e4
_HELD_FITS = 6  # at most, without inertia: see fit
# Fewer samples than this are refused before any fit: the held-out check fits on four
# fifths of them, which must still far outnumber the (up to 19) parameters.
MIN_SAMPLES = 100
_INERTIA = ('ixx', 'ixy', 'ixz', 'iyy', 'iyz', 'izz')
_UNIT_INERTIA = np.array([10.0, 0.0, 0.0, 10.0, 0.0, 10.0])  # a valid tensor to differ from
_INERTIA_INDEX = ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2))  # URDF order in the tensor


class NotExcited(RpsForceMonitorError):
    """The motion does not excite some parameters: they are named, with the condition number."""

    def __init__(self, names: Sequence[str], condition_number: float) -> None:
        self.names, self.condition_number = tuple(names), condition_number
        super().__init__(
            f'the motion does not excite {", ".join(self.names)} (condition number '
            f'{condition_number:.3g} of the scaled regressor, limit {CONDITION_LIMIT:g}): '
            'record a motion that moves every leg both ways at several speeds, or fit '
            'without them')


@dataclasses.dataclass(frozen=True)
class MotionSamples:
    """Free motion, one row per cycle: leg lengths, rates, accelerations and efforts."""

    stamps_ns: np.ndarray  # (n,) int64
    lengths: FloatArray  # (n, 3) m
    rates: FloatArray  # (n, 3) m/s
    accelerations: FloatArray  # (n, 3) m/s²
    efforts: FloatArray  # (n, 3) N, the sign of actuator_forces

    def __len__(self) -> int:
        return len(self.stamps_ns)

    def take(self, rows: np.ndarray) -> MotionSamples:
        """Return the samples at ``rows`` (indices or a mask)."""
        return MotionSamples(self.stamps_ns[rows], self.lengths[rows], self.rates[rows],
                             self.accelerations[rows], self.efforts[rows])


def parameter_names(inertia: bool = False) -> list[str]:
    """Return the fitted parameters' names, in the regressor's column order."""
    names = ['platform_mass', 'platform_first_moment_x', 'platform_first_moment_y',
             'platform_first_moment_z']
    if inertia:
        names += [f'platform_inertia_{k}' for k in _INERTIA]
    for kind in ('friction_coulomb', 'friction_viscous', 'effort_offset'):
        names += [f'limb{i}_{kind}' for i in (1, 2, 3)]
    return names


def regressor(config: MechanismConfig, samples: MotionSamples, *, inertia: bool = False,
              deadband: float = 0.001) -> tuple[FloatArray, FloatArray, np.ndarray]:
    """
    Return Y (3n, p), the links' own A_0 (3n,) and which samples solved (n,), Eq. I1.

    Rows are sample by sample, actuator 1 to 3; a sample whose pose does not solve
    (unreachable, singular) has NaN rows and False in the mask. The platform's columns
    are differences of batch solves of ``config`` with the platform's mass properties
    replaced, everything else (geometry, links, gravity) held as ``config`` has it;
    without ``inertia`` the platform's inertia tensor is ``config``'s, taken about c,
    and part of A_0.
    """
    def actuator_forces(**platform: Any) -> FloatArray:
        mechanism = Mechanism(dataclasses.replace(config, **platform))
        batch = mechanism.solve_batch(samples.lengths, None, leg_rates=samples.rates,
                                      leg_accelerations=samples.accelerations)
        return np.asarray(batch.actuator_forces, dtype=float)

    # Without ``inertia`` the platform's tensor is the file's, taken about c: known.
    zero = {'platform_mass': 0.0, 'platform_mass_centre': (0.0, 0.0, 0.0),
            'platform_inertia': (0.0,) * 6 if inertia else tuple(config.platform_inertia)}
    links = actuator_forces(**zero)
    # The inertia's columns: with no mass the tensor about the mass centre is the one
    # about c; differences from a valid tensor, as the configuration checks them.
    inert = {**zero, 'platform_inertia': tuple(_UNIT_INERTIA)}
    base = actuator_forces(**inert)
    inertial = []
    for k in range(6):
        tensor = _UNIT_INERTIA.copy()
        tensor[k] += 1.0
        inertial.append(actuator_forces(**{**inert, 'platform_inertia': tuple(tensor)}) - base)
    unit_mass = actuator_forces(**{**zero, 'platform_mass': 1.0})
    columns = [unit_mass - links]
    for k in range(3):
        centre = np.zeros(3)
        centre[k] = 1.0
        # m = 1 at c = e_k is a unit first moment and, about c, the point mass's inertia
        # |e_k|^2 E - e_k e_k^T (the parallel-axis term): taken out by its columns.
        moved = actuator_forces(**{**zero, 'platform_mass': 1.0,
                                   'platform_mass_centre': tuple(centre)}) - unit_mass
        shift = np.eye(3) - np.outer(centre, centre)
        for column, (i, j) in zip(inertial, _INERTIA_INDEX):
            moved = moved - shift[i, j] * column
        columns.append(moved)
    if inertia:
        columns += inertial
    n = len(samples)
    rates = samples.rates
    sign = friction_force(rates, np.ones(3), np.zeros(3), deadband)  # s(L'_i)
    for values in (sign, rates, np.ones((n, 3))):
        for i in range(3):
            column = np.zeros((n, 3))
            column[:, i] = values[:, i]
            columns.append(column)
    y = np.stack([c.reshape(-1) for c in columns], axis=1)
    solved = np.isfinite(links).all(axis=1) & np.isfinite(y.reshape(n, 3, -1)).all(axis=(1, 2))
    return y, links.reshape(-1), solved


def smooth(values: FloatArray, window: int) -> FloatArray:
    """
    Return ``values`` (n, ...) averaged over a centred window of ``window`` samples.

    Zero phase: applied alike to the regressor's columns and to the efforts, the same
    linear filter on both sides of e = A_0 + Y π keeps the equation exact while it cuts
    the differentiation's noise (a causal filter would lag one side). The ends average
    what the window holds.
    """
    if window <= 1:
        return values
    half = window // 2
    padded = np.concatenate((np.zeros((1,) + values.shape[1:]), np.cumsum(values, axis=0)))
    n = len(values)
    lo = np.clip(np.arange(n) - half, 0, n)
    hi = np.clip(np.arange(n) + half + 1, 0, n)
    shape = (-1,) + (1,) * (values.ndim - 1)
    out: FloatArray = (padded[hi] - padded[lo]) / (hi - lo).reshape(shape)
    return out


@dataclasses.dataclass(frozen=True)
class Fit:
    """The fitted parameters and how well the motion determines them."""

    names: tuple[str, ...]
    values: FloatArray
    standard_errors: FloatArray
    condition_number: float
    rms: FloatArray  # (3,) N, per actuator, over the samples fitted
    holdout_rms: FloatArray  # (3,) N: the last fifth predicted from the first four fifths
    samples: int
    predicted: FloatArray  # (n, 3) the efforts the fit predicts, for the report
    measured: FloatArray  # (n, 3) the efforts fitted (smoothed as the regressor)

    def value(self, name: str) -> float:
        """Return one parameter's fitted value."""
        return float(self.values[self.names.index(name)])


def fit(config: MechanismConfig, samples: MotionSamples, *, inertia: bool = False,
        deadband: float = 0.001, window: int = 1) -> Fit:
    """
    Fit the parameters of :func:`parameter_names` to free motion by least squares.

    The columns are scaled to unit norm before the solve, so that the condition number
    compares excitation, not units; above :data:`CONDITION_LIMIT` :class:`NotExcited`
    names the parameters in the singular directions. The standard errors are those of
    ordinary least squares, σ² (YᵀY)⁻¹ with σ² the residual variance; the held-out
    check refits on the first four fifths of the samples (in time) and predicts the last.

    Without ``inertia`` the file's tensor is about the mass centre, which the fit moves:
    its share about c, m (|c|² E - c cᵀ), is not linear in (m, m c). The fit is repeated
    with the tensor held about c at the last fit's mass centre, until the mass centre
    moves by less than 1e-9 m (two or three fits: the share is small).
    """
    names = tuple(parameter_names(inertia))
    if len(samples) < MIN_SAMPLES:
        raise RpsForceMonitorError(
            f'too few samples: {len(samples)} joint_states with efforts, at least '
            f'{MIN_SAMPLES} needed to fit {len(names)} parameters and check them')
    if inertia:
        return _fit(config, samples, names, inertia, deadband, window)
    held = config
    centre = np.zeros(3)
    for _ in range(_HELD_FITS):
        result = _fit(held, samples, names, inertia, deadband, window)
        mass, moved = _mass_centre(result)
        if np.abs(moved - centre).max() < 1e-9:
            break
        centre = moved
        tensor = np.array(inertia_matrix(config.platform_inertia)) + mass * (
            centre @ centre * np.eye(3) - np.outer(centre, centre))
        held = dataclasses.replace(config, platform_inertia=tuple(
            float(tensor[i, j]) for i, j in _INERTIA_INDEX))
    return result


def _mass_centre(result: Fit) -> tuple[float, FloatArray]:
    """Return the fitted mass and mass centre (c = m c / m; 0 for no mass)."""
    mass = result.value('platform_mass')
    first = np.array([result.value(f'platform_first_moment_{a}') for a in 'xyz'])
    return mass, first / mass if mass > 0 else np.zeros(3)


def _fit(config: MechanismConfig, samples: MotionSamples, names: tuple[str, ...],
         inertia: bool, deadband: float, window: int) -> Fit:
    y, links, solved = regressor(config, samples, inertia=inertia, deadband=deadband)
    n = len(samples)
    keep = np.flatnonzero(solved)
    if len(keep) * 3 <= len(names):
        raise NotExcited(names, math.inf) if len(keep) else RpsForceMonitorError(
            'no sample of the motion solved: nothing to fit')
    y = smooth(y.reshape(n, 3, -1)[keep], window).reshape(len(keep) * 3, -1)
    target = smooth((samples.efforts - links.reshape(n, 3))[keep], window).reshape(-1)
    scale = np.linalg.norm(y, axis=0)
    scale[scale == 0.0] = 1.0
    scaled = y / scale
    _, singular, vt = np.linalg.svd(scaled, full_matrices=False)
    condition = float(singular[0] / singular[-1]) if singular[-1] > 0 else math.inf
    if condition > CONDITION_LIMIT:
        weak = vt[singular < singular[0] / CONDITION_LIMIT]
        involved = np.abs(weak).max(axis=0) > 0.3
        raise NotExcited([name for name, bad in zip(names, involved) if bad], condition)
    theta = np.linalg.lstsq(scaled, target, rcond=None)[0]
    values = theta / scale
    residual = target - y @ values
    dof = max(len(target) - len(names), 1)
    sigma2 = float(residual @ residual) / dof
    covariance = sigma2 * np.linalg.inv(scaled.T @ scaled)
    errors = np.sqrt(np.diag(covariance)) / scale
    rms = np.sqrt(np.mean(residual.reshape(-1, 3) ** 2, axis=0))
    # Held out: the same system, fitted on the first four fifths, predicts the last.
    cut = int(len(keep) * 0.8) * 3
    early = np.linalg.lstsq(scaled[:cut], target[:cut], rcond=None)[0] / scale
    late = target[cut:] - y[cut:] @ early
    holdout = np.sqrt(np.mean(late.reshape(-1, 3) ** 2, axis=0))
    measured = target.reshape(-1, 3) + 0.0
    predicted = (y @ values).reshape(-1, 3)
    links_kept = smooth(links.reshape(n, 3)[keep], window)
    return Fit(names, values, errors, condition, rms, holdout, len(keep),
               predicted + links_kept, measured + links_kept)


def fitted_parameters(result: Fit, inertia: bool = False) -> dict[str, Any]:
    """
    Return the fit as parameters of the monitor: what a parameters file takes.

    ``platform_mass`` and ``platform_mass_centre`` (c = m c / m), with ``inertia`` the
    tensor about the mass centre (moved from c by the parallel-axis rule), and per
    actuator the friction and offsets.
    """
    mass, centre = _mass_centre(result)
    out: dict[str, Any] = {'platform_mass': mass,
                           'platform_mass_centre': [float(x) for x in centre]}
    if inertia:
        ixx, ixy, ixz, iyy, iyz, izz = (result.value(f'platform_inertia_{k}')
                                        for k in _INERTIA)
        about_c = np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])
        shift = mass * (float(centre @ centre) * np.eye(3) - np.outer(centre, centre))
        tensor = about_c - shift
        out['platform_inertia'] = [float(tensor[0, 0]), float(tensor[0, 1]),
                                   float(tensor[0, 2]), float(tensor[1, 1]),
                                   float(tensor[1, 2]), float(tensor[2, 2])]
    for key, kind in (('actuator_friction_coulomb', 'friction_coulomb'),
                      ('actuator_friction_viscous', 'friction_viscous'),
                      ('actuator_effort_offsets', 'effort_offset')):
        out[key] = [result.value(f'limb{i}_{kind}') for i in (1, 2, 3)]
    return out


def physical_inertia(urdf: Sequence[float]) -> tuple[list[float], bool]:
    """
    Return the nearest physical tensor to a fitted one, and whether it had to be moved.

    A poorly excited component (a platform's yaw, say) can fit to principal moments
    that no body has: one below zero or above the sum of the other two, which the
    monitor refuses. The moments are moved onto the physical set (clipped at 0, then
    projected onto I_3 = I_1 + I_2, the nearest point of the triangle inequality's
    boundary) in the tensor's own principal axes.
    """
    ixx, ixy, ixz, iyy, iyz, izz = (float(x) for x in urdf)
    moments, axes = np.linalg.eigh(np.array([[ixx, ixy, ixz], [ixy, iyy, iyz],
                                             [ixz, iyz, izz]]))
    physical = np.clip(moments, 0.0, None)
    excess = physical[2] - physical[0] - physical[1]
    if excess > 0.0:
        physical += np.array([1.0, 1.0, -1.0]) * excess / 3.0
    if np.array_equal(physical, moments):
        return [ixx, ixy, ixz, iyy, iyz, izz], False
    tensor = (axes * physical) @ axes.T
    return [float(tensor[i, j]) for i, j in _INERTIA_INDEX], True
