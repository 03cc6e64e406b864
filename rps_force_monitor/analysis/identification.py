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
import itertools
import math
from typing import Any, Sequence

import numpy as np

from rps_force_monitor.core.leg_dynamics import friction_force
from rps_force_monitor.core.mechanism import Mechanism
from rps_force_monitor.core.screws import FloatArray
from rps_force_monitor.errors import RpsForceMonitorError
from rps_force_monitor.params.records import MechanismConfig
from rps_force_monitor.params.validation import inertia_matrix, INERTIA_TOLERANCE

__all__ = ['CONDITION_LIMIT', 'Fit', 'MIN_SAMPLES', 'MotionSamples', 'NotExcited', 'Regressor',
           'fit', 'fitted_parameters', 'parameter_names', 'physical_inertia', 'regressor',
           'smooth', 'smooth_transposed']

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
# The physical principal moments' cone: I_i >= 0 and I_j + I_k - I_i >= 0, as rows a . I >= 0.
_MOMENT_CONSTRAINTS = np.vstack((np.eye(3), np.ones((3, 3)) - 2 * np.eye(3)))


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


def _urdf(tensor: FloatArray) -> tuple[float, ...]:
    """Return a symmetric 3x3 tensor as URDF-ordered [ixx, ixy, ixz, iyy, iyz, izz]."""
    return tuple(float(tensor[i, j]) for i, j in _INERTIA_INDEX)


def _point_mass(mass: float, centre: FloatArray) -> FloatArray:
    """Return a point mass's inertia about the origin, m (|c|² E - c cᵀ): the parallel axis."""
    out: FloatArray = mass * (centre @ centre * np.eye(3) - np.outer(centre, centre))
    return out


@dataclasses.dataclass(frozen=True)
class Regressor:
    """
    The pieces of Eq. I1 at every sample: rows sample by sample, actuator 1 to 3.

    ``links`` is what the links alone need (no platform at all); ``platform`` the
    columns of m and m c; ``inertia`` those of the platform's tensor about c (URDF
    order), exact differences since the solve is affine in it; ``drives`` the friction
    and offset columns. ``solved`` is False at a sample whose pose does not solve.
    """

    links: FloatArray  # (3n,)
    platform: FloatArray  # (3n, 4)
    inertia: FloatArray  # (3n, 6)
    drives: FloatArray  # (3n, 9)
    solved: np.ndarray  # (n,) bool

    def system(self, inertia: bool, held: Sequence[float] | FloatArray = (0.0,) * 6
               ) -> tuple[FloatArray, FloatArray]:
        """
        Return Y and A_0 of the fit.

        With ``inertia`` the tensor's columns are in Y, else the tensor ``held`` (about
        c, URDF order) is in A_0.
        """
        if inertia:
            return np.hstack((self.platform, self.inertia, self.drives)), self.links
        offset: FloatArray = self.links + self.inertia @ np.asarray(held, dtype=float)
        return np.hstack((self.platform, self.drives)), offset


def regressor_of(config: MechanismConfig, samples: MotionSamples, *,
                 deadband: float = 0.001) -> Regressor:
    """
    Compute the :class:`Regressor` of ``samples`` by eleven batch solves of ``config``.

    The platform's columns are differences of batch solves with the platform's mass
    properties replaced, everything else (geometry, links, gravity) held as ``config``
    has it. A sample whose pose does not solve (unreachable, singular) has NaN rows.
    """
    def actuator_forces(**platform: Any) -> FloatArray:
        mechanism = Mechanism(dataclasses.replace(config, **platform))
        batch = mechanism.solve_batch(samples.lengths, None, leg_rates=samples.rates,
                                      leg_accelerations=samples.accelerations)
        return np.asarray(batch.actuator_forces, dtype=float).reshape(-1)

    zero = {'platform_mass': 0.0, 'platform_mass_centre': (0.0, 0.0, 0.0),
            'platform_inertia': (0.0,) * 6}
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
    inertia = np.stack(inertial, axis=1)
    unit_mass = actuator_forces(**{**zero, 'platform_mass': 1.0})
    platform = [unit_mass - links]
    for k in range(3):
        centre = np.zeros(3)
        centre[k] = 1.0
        # m = 1 at c = e_k is a unit first moment and, about c, the point mass's inertia
        # |e_k|^2 E - e_k e_k^T (the parallel-axis term): taken out by its columns.
        moved = actuator_forces(**{**zero, 'platform_mass': 1.0,
                                   'platform_mass_centre': tuple(centre)}) - unit_mass
        platform.append(moved - inertia @ np.array(_urdf(_point_mass(1.0, centre))))
    n = len(samples)
    rates = samples.rates
    sign = friction_force(rates, np.ones(3), np.zeros(3), deadband)  # s(L'_i)
    drives = []
    for values in (sign, rates, np.ones((n, 3))):
        for i in range(3):
            column = np.zeros((n, 3))
            column[:, i] = values[:, i]
            drives.append(column.reshape(-1))
    pieces = Regressor(links, np.stack(platform, axis=1), inertia, np.stack(drives, axis=1),
                       np.zeros(n, dtype=bool))
    rows = np.hstack((pieces.links[:, None], pieces.platform, pieces.inertia, pieces.drives))
    solved = np.isfinite(rows.reshape(n, -1)).all(axis=1)
    return dataclasses.replace(pieces, solved=solved)


def regressor(config: MechanismConfig, samples: MotionSamples, *, inertia: bool = False,
              deadband: float = 0.001) -> tuple[FloatArray, FloatArray, np.ndarray]:
    """
    Return Y (3n, p), A_0 (3n,) and which samples solved (n,), Eq. I1.

    Without ``inertia`` the platform's inertia tensor is ``config``'s, taken about c,
    and part of A_0.
    """
    pieces = regressor_of(config, samples, deadband=deadband)
    y, links = pieces.system(inertia, config.platform_inertia)
    return y, links, pieces.solved


def _window_bounds(n: int, window: int) -> tuple[np.ndarray, np.ndarray]:
    half = window // 2
    return (np.clip(np.arange(n) - half, 0, n), np.clip(np.arange(n) + half + 1, 0, n))


def smooth(values: FloatArray, window: int) -> FloatArray:
    """
    Return ``values`` (n, ...) averaged over a centred window of ``window`` samples, S v.

    Zero phase: applied alike to the regressor's columns and to the efforts, the same
    linear filter on both sides of e = A_0 + Y π keeps the equation exact while it cuts
    the differentiation's noise (a causal filter would lag one side). The ends average
    what the window holds.
    """
    if window <= 1:
        return values
    lo, hi = _window_bounds(len(values), window)
    padded = np.concatenate((np.zeros((1,) + values.shape[1:]), np.cumsum(values, axis=0)))
    shape = (-1,) + (1,) * (values.ndim - 1)
    out: FloatArray = (padded[hi] - padded[lo]) / (hi - lo).reshape(shape)
    return out


def smooth_transposed(values: FloatArray, window: int) -> FloatArray:
    """
    Return Sᵀ v for the S of :func:`smooth`: what the standard errors need.

    Row k of S averages the window about k, so column j of S holds 1/count_k at every
    k whose window holds j, which are the k of j's own window: Sᵀ v sums v_k / count_k
    over the window about j.
    """
    if window <= 1:
        return values
    lo, hi = _window_bounds(len(values), window)
    shape = (-1,) + (1,) * (values.ndim - 1)
    weighted = values / (hi - lo).reshape(shape)
    padded = np.concatenate((np.zeros((1,) + values.shape[1:]), np.cumsum(weighted, axis=0)))
    out: FloatArray = padded[hi] - padded[lo]
    return out


@dataclasses.dataclass(frozen=True)
class Fit:
    """The fitted parameters and how well the motion determines them."""

    names: tuple[str, ...]
    values: FloatArray
    standard_errors: FloatArray  # 0 for a parameter held at 0
    condition_number: float
    rms: FloatArray  # (3,) N, per actuator, over the samples fitted
    holdout_rms: FloatArray  # (3,) N: the last fifth predicted from the first four fifths
    samples: int
    predicted: FloatArray  # (n, 3) the efforts the fit predicts, for the report
    measured: FloatArray  # (n, 3) the efforts fitted

    def value(self, name: str) -> float:
        """Return one parameter's fitted value."""
        return float(self.values[self.names.index(name)])


def fit(config: MechanismConfig, samples: MotionSamples, *, inertia: bool = False,
        deadband: float = 0.001, window: int = 1, zero: Sequence[str] = ()) -> Fit:
    """
    Fit the parameters of :func:`parameter_names` to free motion by least squares.

    The columns are scaled to unit norm before the solve, so that the condition number
    compares excitation, not units; above :data:`CONDITION_LIMIT` :class:`NotExcited`
    names the parameters in the singular directions. The fit is to the system smoothed
    over ``window`` samples (S Y π = S (e - A_0)); the standard errors are its
    covariance for white effort noise, σ² B (Sᵀ S Y)ᵀ (Sᵀ S Y) B with B = ((S Y)ᵀ S Y)⁻¹
    (σ² (YᵀY)⁻¹ without smoothing), σ² and the RMS residuals those of the unsmoothed
    system: the smoothing's own averaging does not make them look better than they are.
    The held-out check refits on the first four fifths of the samples (in time) and
    predicts the last. Parameters named in ``zero`` are held at 0 (standard error 0).

    Without ``inertia`` the file's tensor is about the mass centre, which the fit moves:
    its share about c, m (|c|² E - c cᵀ), is not linear in (m, m c). The fit is repeated
    with the tensor held about c at the last fit's mass and mass centre until that
    tensor changes by less than 1e-12 kg m² (two or three fits: the share is small; the
    solves are not repeated).
    """
    names = tuple(parameter_names(inertia))
    pieces = regressor_of(config, samples, deadband=deadband)
    usable = pieces.solved & np.isfinite(samples.efforts).all(axis=1)
    keep = np.flatnonzero(usable)
    if len(keep) < MIN_SAMPLES:
        unsolved = int(np.count_nonzero(~pieces.solved))
        raise RpsForceMonitorError(
            f'too few samples: {len(keep)} joint_states with efforts'
            + (f' ({unsolved} more at poses that do not solve)' if unsolved else '')
            + f', at least {MIN_SAMPLES} needed to fit {len(names)} parameters and check them')
    if inertia:
        y, links = pieces.system(True)
        return _solve(y, links, samples, keep, names, window, zero)
    about_centre = np.array(inertia_matrix(config.platform_inertia), dtype=float)
    held = np.array(_urdf(about_centre))
    for _ in range(_HELD_FITS):
        y, links = pieces.system(False, held)
        result = _solve(y, links, samples, keep, names, window, zero)
        mass, centre = _mass_centre(result)
        moved = np.array(_urdf(about_centre + _point_mass(mass, centre)))
        if np.abs(moved - held).max() < 1e-12:
            break
        held = moved
    return result


def _mass_centre(result: Fit) -> tuple[float, FloatArray]:
    """Return the fitted mass and mass centre (c = m c / m; 0 for no mass)."""
    mass = result.value('platform_mass')
    first = np.array([result.value(f'platform_first_moment_{a}') for a in 'xyz'])
    return mass, first / mass if mass > 0 else np.zeros(3)


def _solve(y: FloatArray, links: FloatArray, samples: MotionSamples, keep: np.ndarray,
           names: tuple[str, ...], window: int, zero: Sequence[str]) -> Fit:
    n, m = len(samples), len(keep)
    free = [k for k, name in enumerate(names) if name not in zero]
    fitted = [names[k] for k in free]
    regressor = y.reshape(n, 3, -1)[keep][:, :, free]  # (m, 3, p)
    target = (samples.efforts - links.reshape(n, 3))[keep]  # (m, 3)
    smoothed = smooth(regressor, window).reshape(3 * m, -1)
    scale = np.linalg.norm(smoothed, axis=0)
    scale[scale == 0.0] = 1.0
    scaled = smoothed / scale
    _, singular, vt = np.linalg.svd(scaled, full_matrices=False)
    condition = float(singular[0] / singular[-1]) if singular[-1] > 0 else math.inf
    if condition > CONDITION_LIMIT:
        weak = vt[singular < singular[0] / CONDITION_LIMIT]
        involved = np.abs(weak).max(axis=0) > 0.3
        raise NotExcited([name for name, bad in zip(fitted, involved) if bad], condition)
    smoothed_target = smooth(target, window).reshape(-1)
    theta = np.linalg.lstsq(scaled, smoothed_target, rcond=None)[0]
    values = theta / scale
    flat = regressor.reshape(3 * m, -1)
    residual = target.reshape(-1) - flat @ values  # of the unsmoothed system
    sigma2 = float(residual @ residual) / max(3 * m - len(free), 1)
    bread = np.linalg.inv(scaled.T @ scaled)
    meat = smooth_transposed(scaled.reshape(m, 3, -1), window).reshape(3 * m, -1)
    covariance = sigma2 * bread @ (meat.T @ meat) @ bread
    errors = np.sqrt(np.diag(covariance)) / scale
    rms = np.sqrt(np.mean(residual.reshape(-1, 3) ** 2, axis=0))
    # Held out: the same system, fitted on the first four fifths, predicts the last.
    cut = int(m * 0.8) * 3
    early = np.linalg.lstsq(scaled[:cut], smoothed_target[:cut], rcond=None)[0] / scale
    late = target.reshape(-1)[cut:] - flat[cut:] @ early
    holdout = np.sqrt(np.mean(late.reshape(-1, 3) ** 2, axis=0))
    all_values, all_errors = np.zeros(len(names)), np.zeros(len(names))
    all_values[free], all_errors[free] = values, errors
    links_kept = links.reshape(n, 3)[keep]
    return Fit(names, all_values, all_errors, condition, rms, holdout, m,
               (flat @ values).reshape(-1, 3) + links_kept, target + links_kept)


def fitted_parameters(result: Fit, inertia: bool = False) -> dict[str, Any]:
    """
    Return the fit as parameters of the monitor: what a parameters file takes.

    ``platform_mass`` and ``platform_mass_centre`` (c = m c / m), with ``inertia`` the
    tensor about the mass centre (moved from c by the parallel-axis rule), and per
    actuator the friction and offsets. A mass not above zero is no platform's: refused.
    """
    mass, centre = _mass_centre(result)
    if not mass > 0.0:
        error = result.standard_errors[result.names.index('platform_mass')]
        raise RpsForceMonitorError(
            f'the fitted platform mass is {mass:.4g} +- {error:.2g} kg, not above 0: the '
            "motion, or the parameters file's links and geometry, do not match the machine")
    out: dict[str, Any] = {'platform_mass': mass,
                           'platform_mass_centre': [float(x) for x in centre]}
    if inertia:
        about_c = np.array(inertia_matrix([result.value(f'platform_inertia_{k}')
                                           for k in _INERTIA]))
        out['platform_inertia'] = list(_urdf(about_c - _point_mass(mass, centre)))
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
    monitor refuses. The moments are projected onto that cone (I_i >= 0,
    I_j + I_k >= I_i), the nearest point in the Euclidean sense, found over its faces:
    the projection onto each subspace of active constraints, the nearest that is
    feasible. The tensor keeps its principal axes. Within the tolerance the monitor
    allows (INERTIA_TOLERANCE of the largest moment) nothing is moved.
    """
    tensor = np.array(inertia_matrix([float(x) for x in urdf]))
    moments, axes = np.linalg.eigh(tensor)
    slack = INERTIA_TOLERANCE * float(np.abs(moments).max())
    if (_MOMENT_CONSTRAINTS @ moments >= -slack).all():
        return [float(x) for x in urdf], False
    best, distance = np.zeros(3), float(moments @ moments)
    for active in itertools.product((False, True), repeat=len(_MOMENT_CONSTRAINTS)):
        rows = _MOMENT_CONSTRAINTS[list(active)]
        if not len(rows):
            continue
        point = moments - np.linalg.pinv(rows) @ (rows @ moments)
        gap = float((point - moments) @ (point - moments))
        if gap < distance and (_MOMENT_CONSTRAINTS @ point >= -1e-12).all():
            best, distance = point, gap
    return list(_urdf((axes * best) @ axes.T)), True
