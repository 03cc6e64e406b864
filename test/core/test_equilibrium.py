"""
Each of the seven bodies' six equilibrium equations, rebuilt from the published numbers alone.

The check uses only what a user receives (pose, leg lengths, the reactions in their
docs/conventions.md frames) and its own geometry: nothing from the solver's internals.
"""

from __future__ import annotations

from helpers import random_dofs
import numpy as np
from scipy.spatial.transform import Rotation


def _limb_frames(mechanism, solution):
    """Leg-frame axes (u, v, w) and the points A_i, a_i, rebuilt from the published pose."""
    cfg = mechanism.config
    theta = np.radians(cfg.limb_angles_deg)
    radial = np.stack((np.cos(theta), np.sin(theta), np.zeros(3)), axis=1)
    base_joints = cfg.base_radius * radial
    rotation = Rotation.from_quat(solution.orientation_xyzw).as_matrix()
    spheres = solution.position + (cfg.platform_radius * radial) @ rotation.T
    u = np.stack((np.sin(theta), -np.cos(theta), np.zeros(3)), axis=1)
    w = (spheres - base_joints) / solution.lengths[:, None]
    v = np.cross(w, u)
    return u, v, w, base_joints, spheres, rotation


def _wrench_about(force, moment, point, about):
    return np.concatenate((force, moment + np.cross(point - about, force)))


def test_every_body_is_in_equilibrium(heavy):
    rng = np.random.default_rng(99)
    cfg = heavy.config
    g = np.asarray(cfg.gravity)
    for height, azimuth, tilt in zip(*random_dofs(rng, 60)):
        lengths = heavy.inverse_kinematics(height, azimuth, tilt).lengths[0]
        platform_load = rng.normal(0, 30, 6)
        link_loads = {f'limb{i}_{b}': rng.normal(0, 5, 6) for i in (1, 2, 3) for b in 'st'}
        sol = heavy.solve(lengths, platform_load, link_loads)
        u, v, w, base_joints, spheres, rotation = _limb_frames(heavy, sol)
        c = sol.position
        platform_com = c + rotation @ np.asarray(cfg.platform_mass_centre)
        total_platform = (_wrench_about(platform_load[:3], platform_load[3:], c, c)
                          + _wrench_about(cfg.platform_mass * g, np.zeros(3), platform_com, c))
        for k in range(3):
            leg = np.stack((u[k], v[k], w[k]), axis=1)  # columns: leg axes in base
            s_force = leg @ sol.spherical[k]
            p_force, p_moment = leg @ sol.prismatic[k][:3], leg @ sol.prismatic[k][3:]
            r_force, r_moment = leg @ sol.revolute[k][:3], leg @ sol.revolute[k][3:]
            actuator = sol.actuator_forces[k] * w[k]
            a_k, big_a = spheres[k], base_joints[k]
            t_com = a_k + leg @ np.asarray(cfg.link_t_mass_centre[k])
            s_com = big_a + leg @ np.asarray(cfg.link_s_mass_centre[k])
            t_load = link_loads[f'limb{k + 1}_t']
            s_load = link_loads[f'limb{k + 1}_s']
            # Link t: S at a_i, P and the actuator (moments about A_i), its load and weight.
            link_t = (_wrench_about(s_force, np.zeros(3), a_k, big_a)
                      + np.concatenate((p_force + actuator, p_moment))
                      + _wrench_about(t_load[:3] + cfg.link_t_mass[k] * g, t_load[3:], t_com,
                                      big_a))
            # Link s: R from the base, minus P and the actuator, its load and weight.
            link_s = (np.concatenate((r_force - p_force - actuator, r_moment - p_moment))
                      + _wrench_about(s_load[:3] + cfg.link_s_mass[k] * g, s_load[3:], s_com,
                                      big_a))
            np.testing.assert_allclose(link_t, 0.0, atol=1e-10)
            np.testing.assert_allclose(link_s, 0.0, atol=1e-10)
            total_platform -= _wrench_about(s_force, np.zeros(3), a_k, c)
        np.testing.assert_allclose(total_platform, 0.0, atol=1e-10)
        assert sol.residual < 1e-10
        # The joints carry nothing they cannot: P no force along w, R no moment about u.
        assert sol.prismatic[:, 2].tolist() == [0.0] * 3
        assert sol.revolute[:, 3].tolist() == [0.0] * 3
