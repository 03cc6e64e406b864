"""
Every parameter, declared once as data: its type, default, range and description.

The mechanism's (:data:`MECHANISM_PARAMETERS`, read into
:class:`~rps_force_monitor.params.records.MechanismConfig`) and the monitoring
cycle's (:data:`MONITOR_PARAMETERS`, read into
:class:`~rps_force_monitor.params.records.MonitorConfig`). The node declares its ROS
parameters from these tables and its ``--help`` lists them; the offline tools check
the same keys and ranges, so that no two of them can disagree about a key, a value or
a range.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any


NODE_NAME = 'rps_force_monitor'
_INF = math.inf
# Finite upper bounds, generous beyond any 3-RPS machine, so that a parameter panel can
# draw a slider; where the physics has its own limit (a time constant, a tolerance), the
# row states it.
_LENGTH = 100.0  # m
_MASS = 1e5  # kg
_FORCE = 1e8  # N, N m, N s/m
_SECONDS = 3600.0
_CONDITION = 1e16  # about 1 / machine epsilon: beyond it the solve means nothing


@dataclasses.dataclass(frozen=True)
class ParameterSpec:
    """One declared parameter: what it means and which values it admits."""

    name: str
    kind: str  # 'double', 'integer', 'bool', 'string', 'double_array' or 'string_array'
    default: Any  # None: required
    description: str
    minimum: float = -_INF
    maximum: float = _INF
    exclusive_minimum: bool = False
    lengths: tuple[int, ...] = ()  # admitted array lengths for 'double_array'
    # True: can be set while the node is configured (inactive or active), validated by the
    # same table; False: only while it is unconfigured, read at the next configure
    # (geometry, masses, layout, frames).
    live: bool = False
    # Read once, at construction (autostart): read-only for rclpy in every state.
    read_only: bool = False

    def interval(self) -> str:
        """Return the admitted range in interval notation, ``(0, inf)`` say."""
        low = '(' if self.exclusive_minimum else '['
        high = ']' if math.isfinite(self.maximum) else ')'
        return f'{low}{self.minimum:g}, {self.maximum:g}{high}'


MECHANISM_PARAMETERS: dict[str, ParameterSpec] = {
    spec.name: spec
    for spec in (
        ParameterSpec('base_radius', 'double', None,
                      'Circumradius R of the base triangle A1 A2 A3 (m).',
                      minimum=0.0, exclusive_minimum=True, maximum=_LENGTH),
        ParameterSpec('platform_radius', 'double', None,
                      'Circumradius r of the platform triangle a1 a2 a3 (m).',
                      minimum=0.0, exclusive_minimum=True, maximum=_LENGTH),
        ParameterSpec('limb_angles_deg', 'double_array', [0.0, 240.0, 120.0],
                      'Angle theta_i of limb i about the base z axis (deg); the three must be '
                      '120 deg apart. The paper numbers them (0, 240, 120).',
                      lengths=(3,)),
        ParameterSpec('link_s_length', 'double', None,
                      'Length l_s of link s, from the R joint at A_i along the leg (m).',
                      minimum=0.0, exclusive_minimum=True, maximum=_LENGTH),
        ParameterSpec('link_t_length', 'double', None,
                      'Length l_t of link t, from the S joint at a_i back along the leg (m).',
                      minimum=0.0, exclusive_minimum=True, maximum=_LENGTH),
        ParameterSpec('leg_length_range', 'double_array', [],
                      'Stroke of the actuators: the leg lengths L_i admitted, [min, max] (m); '
                      'a length outside is refused as beyond_stroke. Default [0, l_s + l_t]: '
                      'the two links of a leg must overlap to be connected.',
                      minimum=0.0, lengths=(0, 2), maximum=2 * _LENGTH),
        ParameterSpec('platform_mass', 'double', 0.0, 'Mass of the platform (kg).',
                      minimum=0.0, maximum=_MASS),
        ParameterSpec('link_s_mass', 'double_array', [0.0],
                      'Mass of link s (kg): one value for all limbs or one per limb.',
                      minimum=0.0, lengths=(1, 3), maximum=_MASS),
        ParameterSpec('link_t_mass', 'double_array', [0.0],
                      'Mass of link t (kg): one value for all limbs or one per limb.',
                      minimum=0.0, lengths=(1, 3), maximum=_MASS),
        ParameterSpec('platform_mass_centre', 'double_array', [0.0, 0.0, 0.0],
                      'Mass centre of the platform in platform coordinates (m).',
                      lengths=(3,)),
        ParameterSpec('link_s_mass_centre', 'double_array', [],
                      'Mass centre of link s in leg-frame axes from A_i (m): three values for '
                      'all limbs or nine (limb by limb). Default (0, 0, l_s / 2).',
                      lengths=(0, 3, 9)),
        ParameterSpec('link_t_mass_centre', 'double_array', [],
                      'Mass centre of link t in leg-frame axes from a_i (m): three values for '
                      'all limbs or nine (limb by limb). Default (0, 0, -l_t / 2).',
                      lengths=(0, 3, 9)),
        ParameterSpec('platform_inertia', 'double_array', [0.0] * 6,
                      'Inertia tensor of the platform about its mass centre in platform axes, '
                      'URDF order [ixx, ixy, ixz, iyy, iyz, izz] (kg m^2).', lengths=(6,)),
        ParameterSpec('link_s_inertia', 'double_array', [0.0] * 6,
                      'Inertia tensor of link s about its mass centre in leg-frame axes, URDF '
                      'order (kg m^2): six values for all limbs or eighteen (limb by limb).',
                      lengths=(6, 18)),
        ParameterSpec('link_t_inertia', 'double_array', [0.0] * 6,
                      'Inertia tensor of link t about its mass centre in leg-frame axes, URDF '
                      'order (kg m^2): six values for all limbs or eighteen (limb by limb).',
                      lengths=(6, 18)),
        ParameterSpec('gravity', 'double_array', [0.0, 0.0, -9.81],
                      'Gravitational acceleration in base axes (m/s^2).', lengths=(3,)),
        ParameterSpec('condition_number_limit', 'double', 1000.0,
                      'Poses whose platform main-pair system has a 1-norm condition number '
                      'above this are refused as singular.', minimum=1.0,
                      exclusive_minimum=True, maximum=_CONDITION),
        ParameterSpec('fk_tolerance', 'double', 1e-12,
                      'Forward kinematics stops when every platform side closes to this (m).',
                      minimum=0.0, exclusive_minimum=True, maximum=1e-3),
        ParameterSpec('fk_max_iterations', 'integer', 50,
                      'Newton iterations forward kinematics may take before it gives up.',
                      minimum=1, maximum=1000),
    )
}

_RATING = 'Rated load for the diagnostics, 0 for none: '
MONITOR_PARAMETERS: dict[str, ParameterSpec] = {
    spec.name: spec
    for spec in (
        ParameterSpec('actuator_joints', 'string_array',
                      ['limb1_prismatic', 'limb2_prismatic', 'limb3_prismatic'],
                      'Names in joint_states of the three actuated prismatic joints, limb 1 '
                      'to 3.', lengths=(3,)),
        ParameterSpec('length_offsets', 'double_array', [0.0, 0.0, 0.0],
                      'Leg length L_i = joint position + offset_i (m).', lengths=(3,)),
        ParameterSpec('wrench_timeout', 'double', 0.05,
                      'A platform wrench is fresh for a cycle when its stamp is no older than '
                      "this before the cycle's joint_states stamp (s).", minimum=0.0,
                      live=True, maximum=_SECONDS),
        ParameterSpec('platform_wrench_required', 'bool', True,
                      'Refuse cycles without a fresh platform wrench; false: solve with gravity '
                      'alone until a wrench arrives, and with the last fresh one after.',
                      live=True),
        ParameterSpec('sensor_frame_names', 'string_array', [],
                      'Wrench sensor frames fixed on the platform, each given by '
                      'sensor_frames.<name>.translation (m, platform coordinates) and '
                      'sensor_frames.<name>.rotation_xyzw (R_platform_sensor).'),
        ParameterSpec('frame_prefix', 'string', '',
                      'Prefix of every published frame id (base, limb{i}_leg_top, ...).'),
        ParameterSpec('actuator_force_rating', 'double', 0.0, _RATING + 'actuators (N).',
                      minimum=0.0, live=True, maximum=_FORCE),
        ParameterSpec('spherical_force_rating', 'double', 0.0, _RATING + 'S joints (N).',
                      minimum=0.0, live=True, maximum=_FORCE),
        ParameterSpec('prismatic_force_rating', 'double', 0.0, _RATING + 'P joint forces (N).',
                      minimum=0.0, live=True, maximum=_FORCE),
        ParameterSpec('prismatic_moment_rating', 'double', 0.0,
                      _RATING + 'P joint moments about A_i (N m).', minimum=0.0,
                      maximum=_FORCE, live=True),
        ParameterSpec('revolute_force_rating', 'double', 0.0, _RATING + 'R joint forces (N).',
                      minimum=0.0, live=True, maximum=_FORCE),
        ParameterSpec('revolute_moment_rating', 'double', 0.0,
                      _RATING + 'R joint moments (N m).', minimum=0.0, live=True, maximum=_FORCE),
        ParameterSpec('load_warn_fraction', 'double', 0.8,
                      'Diagnostics warn when a load exceeds this fraction of its rating.',
                      minimum=0.0, exclusive_minimum=True, live=True, maximum=100.0),
        ParameterSpec('load_error_fraction', 'double', 1.0,
                      'Diagnostics report an error above this fraction of a rating.',
                      minimum=0.0, exclusive_minimum=True, live=True, maximum=100.0),
        ParameterSpec('condition_number_warn', 'double', 100.0,
                      'Diagnostics warn above this condition number (near a singularity).',
                      minimum=1.0, live=True, maximum=_CONDITION),
        ParameterSpec('diagnostics_period', 'double', 1.0,
                      'Seconds between two /diagnostics messages.', minimum=0.01,
                      maximum=3600.0, live=True),
        ParameterSpec('input_timeout', 'double', 0.5,
                      'joint_states older than this (node clock, s) are reported stale.',
                      minimum=0.0, exclusive_minimum=True, live=True, maximum=_SECONDS),
        ParameterSpec('hardware_id', 'string', '3rps',
                      'hardware_id of the diagnostic statuses.', live=True),
        ParameterSpec('inertia_enabled', 'bool', False,
                      "Add every body's inertia force and moment (d'Alembert) to the loads: "
                      'leg rates from joint_states velocities, or differentiated.'),
        ParameterSpec('acceleration_filter_time_constant', 'double', 0.005,
                      'Time constant of the first-order low-pass on the differentiated leg '
                      'rates that gives the leg accelerations (s); 0 for none.', minimum=0.0,
                      maximum=10.0, live=True),
        ParameterSpec('publish_markers', 'bool', False,
                      "Publish the reaction forces as arrows, with the legs and the platform's "
                      'outline (visualization_msgs/MarkerArray).',
                      live=True),
        ParameterSpec('marker_scale', 'double', 0.002,
                      'Arrow length per newton of the reaction markers (m/N).',
                      minimum=0.0, exclusive_minimum=True, live=True, maximum=100.0),
        ParameterSpec('base_frame', 'string', 'base',
                      'Frame id of the base (after frame_prefix): the parent of every '
                      'transform on /tf and the frame of platform_pose.'),
        ParameterSpec('platform_frame', 'string', 'platform',
                      'Frame id of the platform (after frame_prefix), at c with the '
                      "platform's axes."),
        ParameterSpec('wrench_bias', 'double_array', [0.0] * 6,
                      'Bias subtracted from every platform_wrench reading in '
                      'wrench_bias_frame, before the filter: [fx, fy, fz, tx, ty, tz] (N, N m). '
                      '~/zero_wrench sets it.', lengths=(6,), live=True),
        ParameterSpec('wrench_bias_frame', 'string', '',
                      'frame_id of the readings wrench_bias applies to, as they arrive: '
                      'base_frame, platform_frame or a sensor_frame_names entry (with or '
                      'without frame_prefix); empty with a zero bias.', live=True),
        ParameterSpec('zero_wrench_samples', 'integer', 100,
                      'Platform wrench readings ~/zero_wrench averages: the last ones received.',
                      minimum=1, maximum=100000, live=True),
        ParameterSpec('wrench_filter_time_constant', 'double', 0.0,
                      'Time constant of the first-order low-pass on platform_wrench, per '
                      'message from header stamps (s); 0 for none.', minimum=0.0,
                      maximum=10.0, live=True),
        ParameterSpec('publish_tf', 'bool', True,
                      'Publish base -> platform and the six leg frames on /tf (when tf2_msgs '
                      'is installed).', live=True),
        ParameterSpec('tf_period', 'double', 0.0,
                      'Seconds between two /tf messages, by the cycle stamps; 0: every cycle.',
                      minimum=0.0, maximum=3600.0, live=True),
        ParameterSpec('wrench_source', 'string', 'sensor',
                      "The cycle's platform wrench: 'sensor' (platform_wrench) or 'efforts' "
                      "(estimated from the actuators' joint_states efforts, effort_model)."),
        ParameterSpec('effort_model', 'string', 'tool_force',
                      "Contact model of the estimate from the efforts: 'tool_force' (a force at "
                      "tool_point) or 'heave_tilt' (a force along the platform normal and the "
                      'two tilting moments, at c).', live=True),
        ParameterSpec('tool_point', 'double_array', [0.0, 0.0, 0.1],
                      'Point of the tool_force model, platform frame (m); a point in the '
                      "platform's plane cannot show horizontal forces at the home pose.",
                      lengths=(3,), live=True),
        ParameterSpec('actuator_friction_coulomb', 'double_array', [0.0, 0.0, 0.0],
                      'Coulomb friction of each drive (N), subtracted from its effort with '
                      'the sign of its rate (smooth through friction_velocity_deadband).',
                      minimum=0.0, lengths=(3,), live=True, maximum=_FORCE),
        ParameterSpec('actuator_friction_viscous', 'double_array', [0.0, 0.0, 0.0],
                      'Viscous friction of each drive (N s/m).', minimum=0.0, lengths=(3,),
                      live=True, maximum=_FORCE),
        ParameterSpec('friction_velocity_deadband', 'double', 0.001,
                      'Leg rate below which the Coulomb friction grows linearly from 0 (m/s); '
                      '0: the sign itself.', minimum=0.0, maximum=1.0, live=True),
        ParameterSpec('actuator_effort_offsets', 'double_array', [0.0, 0.0, 0.0],
                      'Offset of each effort reading (N), subtracted first.', lengths=(3,),
                      live=True),
        ParameterSpec('observer_gain', 'double', 50.0,
                      'Gain K of the momentum observer of the effort residual (1/s): it follows '
                      'with time constant 1/K; 0: the direct form with the estimated '
                      'accelerations.', minimum=0.0, maximum=1e5, live=True),
        ParameterSpec('estimate_condition_limit', 'double', 100.0,
                      'The effort estimate is refused as unobservable above this condition '
                      'number of its 3 x 3 system.', minimum=1.0, exclusive_minimum=True,
                      live=True, maximum=_CONDITION),
        ParameterSpec('contact_threshold', 'double_array', [20.0],
                      'contact turns true when an effort residual exceeds this (N): one value '
                      'or one per actuator.', minimum=0.0, exclusive_minimum=True,
                      lengths=(1, 3), live=True, maximum=_FORCE),
        ParameterSpec('contact_release', 'double_array', [10.0],
                      'contact turns false again when every residual is below this (N), at most '
                      'contact_threshold: one value or one per actuator.', minimum=0.0,
                      lengths=(1, 3), live=True, maximum=_FORCE),
        ParameterSpec('consistency_threshold', 'double', 0.0,
                      'With wrench_source sensor and efforts in joint_states: /diagnostics '
                      'warns when an effort differs from the forces the sensor wrench needs by '
                      'more than this (N) for consistency_duration; 0: no check.',
                      minimum=0.0, live=True, maximum=_FORCE),
        ParameterSpec('consistency_duration', 'double', 0.5,
                      'Seconds the sensor and the efforts must disagree before the warning.',
                      minimum=0.0, live=True, maximum=_SECONDS),
        ParameterSpec('autostart', 'bool', True,
                      'Configure and activate the (lifecycle) node at start-up; false: wait '
                      'in the unconfigured state for lifecycle transitions.', read_only=True),
    )
}

PARAMETERS: dict[str, ParameterSpec] = {**MECHANISM_PARAMETERS, **MONITOR_PARAMETERS}

SENSOR_FRAME_KEYS = ('translation', 'rotation_xyzw')


def sensor_frame_parameters(name: str) -> dict[str, ParameterSpec]:
    """Return the two parameters of one sensor frame, translation (required) then rotation."""
    translation, rotation = (f'sensor_frames.{name}.{key}' for key in SENSOR_FRAME_KEYS)
    return {
        translation: ParameterSpec(translation, 'double_array', None,
                                   f'Origin of sensor frame {name} in platform coordinates (m).',
                                   lengths=(3,)),
        rotation: ParameterSpec(rotation, 'double_array', [0.0, 0.0, 0.0, 1.0],
                                f'R_platform_sensor of sensor frame {name}, unit quaternion '
                                '(x, y, z, w).', lengths=(4,)),
    }


ROS_PARAMETERS: dict[str, ParameterSpec] = {
    spec.name: spec
    for spec in (
        ParameterSpec('use_sim_time', 'bool', False,
                      'Take the time from /clock (a replay publishing it) instead of the system '
                      'clock.'),
        ParameterSpec('start_type_description_service', 'bool', True,
                      'Offer the type_description service of the node (ROS 2).'),
    )
}


EXECUTABLES = ('force_monitor', 'rps-force-monitor')  # the node's, as setup.py installs them
