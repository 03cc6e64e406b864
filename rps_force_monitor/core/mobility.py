"""
Mobility by the modified Grübler-Kutzbach criterion and each limb's constraint screws.

Paper, Sec. 2.2: ``M = d (n - g - 1) + sum f_i + nu`` (Eq. (1)), ``d = 6 - lambda``
(Eq. (2)). The joint screws of a limb (Eq. (3)) are built at a pose and the
reciprocal screws are computed from them (:func:`screws.reciprocal_system`), not
typed in: one constraint force per limb along u_i through a_i (Eq. (4)), and a
second one along w_i through a_i once the P joint is locked (Eqs. (6)-(7)).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from rps_force_monitor.core.geometry import Geometry
from rps_force_monitor.core.kinematics import Poses
from rps_force_monitor.core.screws import (
    FloatArray, free_screw, line_screw, RANK_TOLERANCE, reciprocal_system)

__all__ = ['MobilityAnalysis', 'analyse_mobility', 'grubler_kutzbach', 'limb_joint_screws']


def grubler_kutzbach(links: int, joints: int, freedoms: int, *, common_constraints: int = 0,
                     redundant_constraints: int = 0) -> int:
    """
    Count the mobility by the modified Grübler-Kutzbach criterion, Eqs. (1)-(2).

    >>> grubler_kutzbach(8, 9, 15)  # the 3-RPS, Eq. (5)
    3
    >>> grubler_kutzbach(6, 6, 10)  # the RPSSPR sub-mechanism, Eq. (9)
    4
    """
    order = 6 - common_constraints
    return order * (links - joints - 1) + freedoms + redundant_constraints


def limb_joint_screws(geometry: Geometry, poses: Poses, limb: int, sample: int = 0,
                      *, lock_prismatic: bool = False) -> FloatArray:
    """
    Build the unit twists of one limb's joints at one pose, in base coordinates (Eq. (3)).

    R about u_i through A_i; P along w_i; S as three revolutes about u_i, v_i, w_i
    through a_i. With ``lock_prismatic`` the P twist is left out (Eq. (6)).
    """
    u = geometry.revolute_axis[limb]
    v = poses.leg_normal[sample, limb]
    w = poses.leg_axis[sample, limb]
    a = poses.sphere_centres[sample, limb]
    twists = [line_screw(u, geometry.base_joints[limb])]
    if not lock_prismatic:
        twists.append(free_screw(w))
    twists += [line_screw(axis, a) for axis in (u, v, w)]
    return np.array(twists)


@dataclasses.dataclass(frozen=True)
class MobilityAnalysis:
    """The counts of Eq. (1) and each limb's constraint screws (rows, Plücker order)."""

    links: int
    joints: int
    freedoms: int
    common_constraints: int
    redundant_constraints: int
    mobility: int
    limb_constraints: tuple[FloatArray, ...]


def analyse_mobility(geometry: Geometry, poses: Poses, sample: int = 0, *,
                     rank_tolerance: float = RANK_TOLERANCE) -> MobilityAnalysis:
    """
    Mobility of the 3-RPS at one pose from its joint screws.

    lambda counts the screws reciprocal to all 15 joint twists (common
    constraints); nu the limb constraints that are linearly dependent on the others
    (redundant ones), beyond the common ones. ``rank_tolerance`` decides when screws
    count as dependent (:data:`~rps_force_monitor.core.screws.RANK_TOLERANCE`).
    """
    joint_screws = [limb_joint_screws(geometry, poses, k, sample) for k in range(3)]
    common = reciprocal_system(np.concatenate(joint_screws),
                               rank_tolerance=rank_tolerance).shape[0]
    constraints = tuple(reciprocal_system(s, rank_tolerance=rank_tolerance)
                        for s in joint_screws)
    stacked = np.concatenate(constraints)
    rank = int(np.linalg.matrix_rank(stacked, tol=rank_tolerance)) if stacked.size else 0
    redundant = stacked.shape[0] - rank - common * (len(constraints) - 1)
    freedoms = sum(s.shape[0] for s in joint_screws)
    links, joints = 8, 9  # base, platform, 3 x (link s, link t); 3 x (R, P, S)
    mobility = grubler_kutzbach(links, joints, freedoms, common_constraints=common,
                                redundant_constraints=redundant)
    return MobilityAnalysis(links=links, joints=joints, freedoms=freedoms,
                            common_constraints=common, redundant_constraints=redundant,
                            mobility=mobility, limb_constraints=constraints)
