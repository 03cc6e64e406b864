"""
Pinocchio's closed-chain inverse dynamics of the 3-RPS: the tests' independent dynamics.

Limb 1 carries the platform through its S joint; limbs 2 and 3 close the loops at
their sphere centres as constraints. The actuator forces follow from Pinocchio's
recursive Newton-Euler (external forces included) and the constraint Jacobians: nine
equations, nine unknowns. Nothing of the package's motion or solver is used but the
position kinematics that places the legs (forward kinematics and the motion of the leg
angles, themselves checked against finite differences).
"""

from __future__ import annotations

import numpy as np
import pytest
from rps_force_monitor.core.kinematics import forward_kinematics_single
from rps_force_monitor.core.motion import motion_of
from rps_force_monitor.params.validation import inertia_matrix
from scipy.spatial.transform import Rotation


class ClosedChain:
    """The mechanism of a Mechanism as a Pinocchio model, and its actuator forces."""

    def __init__(self, mechanism):
        self.pin = pin = pytest.importorskip('pinocchio')
        cfg = mechanism.config
        self.mechanism, self.geometry = mechanism, mechanism.geometry
        model = pin.Model()
        model.gravity.linear = np.asarray(cfg.gravity)
        theta = np.radians(cfg.limb_angles_deg)
        z = np.array([0.0, 0.0, 1.0])
        p_joints, top_frames = [], []
        for k in range(3):
            n = np.array([np.cos(theta[k]), np.sin(theta[k]), 0.0])
            u = np.array([np.sin(theta[k]), -np.cos(theta[k]), 0.0])
            # R about u at A_i; at q = psi the frame's axes are the leg frame (u, v, w).
            placement = pin.SE3(np.stack((u, -z, n), axis=1), cfg.base_radius * n)
            r_joint = model.addJoint(0, pin.JointModelRX(), placement, f'limb{k + 1}_revolute')
            model.appendBodyToJoint(r_joint, pin.Inertia(
                cfg.link_s_mass[k], np.asarray(cfg.link_s_mass_centre[k]),
                np.array(inertia_matrix(cfg.link_s_inertia[k]))), pin.SE3.Identity())
            p_joint = model.addJoint(r_joint, pin.JointModelPZ(), pin.SE3.Identity(),
                                     f'limb{k + 1}_prismatic')
            model.appendBodyToJoint(p_joint, pin.Inertia(
                cfg.link_t_mass[k], np.asarray(cfg.link_t_mass_centre[k]),
                np.array(inertia_matrix(cfg.link_t_inertia[k]))), pin.SE3.Identity())
            p_joints.append(p_joint)
            top_frames.append(model.addFrame(pin.Frame(
                f'limb{k + 1}_top', p_joint, 0, pin.SE3.Identity(), pin.FrameType.OP_FRAME)))
        s_joint = model.addJoint(p_joints[0], pin.JointModelSpherical(), pin.SE3.Identity(),
                                 'limb1_spherical')
        # The spherical joint's frame turns with the platform; c is at -p_1 from a_1.
        self.p1 = p1 = self.geometry.platform_points[0]
        model.appendBodyToJoint(s_joint, pin.Inertia(
            cfg.platform_mass, -p1 + np.asarray(cfg.platform_mass_centre),
            np.array(inertia_matrix(cfg.platform_inertia))), pin.SE3.Identity())
        self.corners = [model.addFrame(pin.Frame(
            f'platform_p{k + 1}', s_joint, 0,
            pin.SE3(np.eye(3), self.geometry.platform_points[k] - p1), pin.FrameType.OP_FRAME))
            for k in (1, 2)]
        self.model, self.data = model, model.createData()
        self.p_joints, self.top_frames, self.s_joint = p_joints, top_frames, s_joint

    def actuator_forces(self, lengths, rates, accels, tool_force=None, tool_point=None):
        """
        Return the actuator forces (3,) of a motion, with a tool force on the platform.

        ``tool_force`` (3,) in platform axes acts at ``tool_point`` (platform frame, m).
        """
        pin, model, data, geometry = self.pin, self.model, self.data, self.geometry
        lengths, rates, accels = (np.asarray(x, dtype=float) for x in (lengths, rates, accels))
        state = forward_kinematics_single(geometry, lengths)
        motion = motion_of(geometry, state, rates.tolist(), accels.tolist())
        platform = Rotation.from_quat(state.orientation_xyzw()).as_matrix()
        u1 = geometry.revolute_axis[0]
        leg1 = np.stack((u1, np.array(state.leg_normal[0]), np.array(state.leg_axis[0])),
                        axis=1)
        relative = leg1.T @ platform
        omega_rel = np.array(motion.platform_angular_velocity) - motion.leg_angle_rates[0] * u1
        alpha_rel = np.array(motion.platform_angular_acceleration) - \
            motion.leg_angle_accelerations[0] * u1
        omega_p = np.array(motion.platform_angular_velocity)
        q, v, a = np.zeros(model.nq), np.zeros(model.nv), np.zeros(model.nv)
        for k in range(3):
            iq, iv = model.idx_qs[self.p_joints[k] - 1], model.idx_vs[self.p_joints[k] - 1]
            q[iq], v[iv], a[iv] = state.leg_angles[k], motion.leg_angle_rates[k], \
                motion.leg_angle_accelerations[k]
            iq, iv = model.idx_qs[self.p_joints[k]], model.idx_vs[self.p_joints[k]]
            q[iq], v[iv], a[iv] = lengths[k], rates[k], accels[k]
        iq, iv = model.idx_qs[self.s_joint], model.idx_vs[self.s_joint]
        q[iq:iq + 4] = Rotation.from_matrix(relative).as_quat()
        # Spherical joint: velocity and acceleration in the child (platform) axes.
        v[iv:iv + 3] = platform.T @ omega_rel
        a[iv:iv + 3] = platform.T @ (alpha_rel - np.cross(omega_p, omega_rel))
        external = [pin.Force.Zero() for _ in range(model.njoints)]
        if tool_force is not None:
            f = np.asarray(tool_force, dtype=float)
            arm = np.asarray(tool_point, dtype=float) - self.p1  # from a_1, platform axes
            external[self.s_joint] = pin.Force(f, np.cross(arm, f))
        tau = pin.rnea(model, data, q, v, a, external)
        pin.computeJointJacobians(model, data, q)
        pin.updateFramePlacements(model, data)
        rows = []
        for corner, top in zip(self.corners, self.top_frames[1:]):
            rows.append(pin.getFrameJacobian(model, data, corner, pin.LOCAL_WORLD_ALIGNED)[:3]
                        - pin.getFrameJacobian(model, data, top, pin.LOCAL_WORLD_ALIGNED)[:3])
            np.testing.assert_allclose(data.oMf[corner].translation,
                                       data.oMf[top].translation, atol=1e-10)  # closed
        constraint = np.vstack(rows)
        np.testing.assert_allclose(constraint @ v, 0.0, atol=1e-10)
        actuated = np.zeros((model.nv, 3))
        for k in range(3):
            actuated[model.idx_vs[self.p_joints[k]], k] = 1.0
        # tau = S f_actuators + J_c^T lambda: nine equations, nine unknowns.
        return np.linalg.solve(np.hstack((actuated, constraint.T)), tau)[:3]
