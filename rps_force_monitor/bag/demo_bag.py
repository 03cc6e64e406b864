"""
The demo's simulated 3-RPS, recorded: a bag to try ``rps-force-replay`` and its kin on.

The scripted motion (heave and a precessing tilt) carrying a payload, and a tool force
that comes and goes, as ``rps-force-demo`` plays them live: here written with rosbags
as ``/joint_states`` (sensor_msgs/JointState, the three actuated joints' positions,
the leg lengths of the paper's mechanism) and ``/platform_wrench``
(geometry_msgs/WrenchStamped, frame ``base``), each cycle's wrench 0.1 ms before its
joint states, at a fixed start time. No ROS is needed.

With ``--excite`` (:func:`write_excite_bag`) it records instead a motion to identify
the machine from: every leg moved both ways at several speeds, free of contact, with
the drives' efforts of a machine that carries a payload the paper's file does not
hold and whose drives have friction and offsets (:data:`EXCITE_TRUTH`).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from rps_force_monitor.core.mechanism import Mechanism

__all__ = ['EXCITE_TRUTH', 'PAYLOAD_KG', 'START_NS', 'excite_motion', 'motion', 'process_force',
           'write_demo_bag', 'write_excite_bag']

PAYLOAD_KG = 8.0
START_NS = 1_700_000_000 * 1_000_000_000  # the bag's first stamp (2023-11-14)
ACTUATED = ['limb1_prismatic', 'limb2_prismatic', 'limb3_prismatic']
# The machine of the exciting motion as it is, in the node's parameters: what
# rps-force-identify is to find from the bag (the README's identify -> monitor).
EXCITE_TRUTH: dict[str, Any] = {
    'platform_mass': PAYLOAD_KG, 'platform_mass_centre': [0.02, -0.015, 0.05],
    'platform_inertia': [0.12, 0.0, 0.0, 0.12, 0.0, 0.2],
    'actuator_friction_coulomb': [6.0, 8.0, 7.0], 'actuator_friction_viscous': [40.0, 30.0, 50.0],
    'actuator_effort_offsets': [1.5, -2.0, 0.5]}
EFFORT_NOISE = 0.3  # N, each drive's effort, as a current-derived force has


def motion(t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Height (m), tilt azimuth and tilt (rad) of the scripted motion at times t (s)."""
    return (0.34 + 0.04 * np.sin(1.3 * t), 0.9 * t, math.radians(9.0) * (1 - np.cos(0.8 * t)))


def process_force(t: float) -> np.ndarray:
    """Payload weight plus a tool force that comes and goes, base axes (N, N m at c)."""
    push = 25.0 * max(0.0, math.sin(2.1 * t)) ** 2
    return np.array([push, 0.4 * push, -9.81 * PAYLOAD_KG - 0.5 * push, 0.0, 0.3, 0.1 * push])


def write_demo_bag(path: Path, mechanism: Mechanism, *, duration: float, rate: float,
                   storage: str = 'mcap', compression: str | None = None) -> int:
    """Write the simulated machine's inputs, ``duration`` s at ``rate`` Hz; return the cycles."""
    period_ns, times = _ticks(duration, rate)
    lengths = mechanism.inverse_kinematics(*motion(times)).lengths
    with _DemoWriter(path, storage, compression) as out:
        joints = out.connection('/joint_states', _JOINTS)
        wrenches = out.connection('/platform_wrench', _WRENCH)
        types = out.store.types
        vector, wrench_of = types['geometry_msgs/msg/Vector3'], types['geometry_msgs/msg/Wrench']
        for tick, (t, row) in enumerate(zip(times.tolist(), lengths)):
            stamp = START_NS + tick * period_ns
            ahead = stamp - 100_000  # the wrench's stamp and log time
            f = process_force(t).tolist()
            out.write(wrenches, ahead, types[_WRENCH](
                header=out.header(ahead, 'base'),
                wrench=wrench_of(force=vector(x=f[0], y=f[1], z=f[2]),
                                 torque=vector(x=f[3], y=f[4], z=f[5]))))
            out.write(joints, stamp, out.joint_state(stamp, row))
    return len(times)


_JOINTS, _WRENCH = 'sensor_msgs/msg/JointState', 'geometry_msgs/msg/WrenchStamped'


def _ticks(duration: float, rate: float) -> tuple[int, np.ndarray]:
    """Return the period (ns) and the times (s) of ``duration`` s at ``rate`` Hz."""
    period_ns = round(1e9 / rate)
    return period_ns, np.arange(int(duration * rate)) * (period_ns * 1e-9)


class _DemoWriter:
    """A rosbags writer of the demo's messages, Jazzy's types, CDR-serialised."""

    def __init__(self, path: Path, storage: str, compression: str | None) -> None:
        from rosbags.typesys import get_typestore, Stores

        from rps_force_monitor.bag.storage import chunk_compression
        from rps_force_monitor.monitoring.messages import time_of

        self.store = get_typestore(Stores.ROS2_JAZZY)
        self._path, self._storage = path, storage
        self._compression = chunk_compression(storage, compression)
        self._time_of = time_of

    def __enter__(self) -> _DemoWriter:
        from rps_force_monitor.bag.storage import open_writer

        self._writer = open_writer(self._path, self._storage, self._compression)
        return self

    def __exit__(self, *exc: object) -> None:
        from rps_force_monitor.bag.storage import close_writer

        close_writer(self._writer, self._path, self._storage)  # as every bag: with its CRCs

    def connection(self, topic: str, msgtype: str) -> Any:
        """Add a topic of ``msgtype``."""
        return self._writer.add_connection(topic, msgtype, typestore=self.store)

    def header(self, stamp_ns: int, frame_id: str = '') -> Any:
        """Return a std_msgs/Header at ``stamp_ns``."""
        types = self.store.types
        return types['std_msgs/msg/Header'](
            stamp=self._time_of(types['builtin_interfaces/msg/Time'], stamp_ns),
            frame_id=frame_id)

    def joint_state(self, stamp_ns: int, positions: Any, velocities: Any = (),
                    efforts: Any = ()) -> Any:
        """Return the actuated joints' sensor_msgs/JointState."""
        return self.store.types[_JOINTS](
            header=self.header(stamp_ns), name=ACTUATED,
            position=np.asarray(positions, dtype=np.float64),
            velocity=np.asarray(velocities, dtype=np.float64),
            effort=np.asarray(efforts, dtype=np.float64))

    def write(self, connection: Any, log_ns: int, message: Any) -> None:
        """Write ``message`` at log time ``log_ns``."""
        self._writer.write(connection, log_ns, self.store.serialize_cdr(
            message, connection.msgtype))


def excite_motion(t: np.ndarray, home: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """
    Leg lengths (m), rates (m/s) and accelerations (m/s²) of the exciting motion at times t.

    Two sines a leg about the ``home`` lengths, of incommensurate frequencies and phases
    that differ from leg to leg: each leg goes both ways at many speeds, and the platform
    heaves and tilts in every direction, which excites the friction, the offsets and the
    payload's mass properties apart. The sines fade in over the first second (a quintic
    smoothstep), so that the machine starts at rest, as a real one does, and the
    monitor's observer starts on a still machine.
    """
    a1, f1 = np.array([0.03, 0.025, 0.02]), np.array([1.3, 1.7, 1.1]) * 2 * math.pi
    a2, f2 = np.array([0.008, 0.01, 0.012]), np.array([4.1, 3.3, 5.2]) * 2 * math.pi
    phase = np.array([0.0, 1.0, 2.0])
    arg1, arg2 = np.outer(t, f1) + phase, np.outer(t, f2) + 2 * phase
    x = a1 * np.sin(arg1) + a2 * np.sin(arg2)
    dx = a1 * f1 * np.cos(arg1) + a2 * f2 * np.cos(arg2)
    ddx = -a1 * f1 ** 2 * np.sin(arg1) - a2 * f2 ** 2 * np.sin(arg2)
    tau = np.clip(t, 0.0, 1.0)[:, None]  # the fade-in, over 1 s: s, s' and s'' 0 at t = 0
    inside = (t < 1.0)[:, None]
    s = tau ** 3 * (10 - 15 * tau + 6 * tau ** 2)
    ds = np.where(inside, 30 * tau ** 2 * (1 - tau) ** 2, 0.0)
    dds = np.where(inside, 60 * tau * (1 - tau) * (1 - 2 * tau), 0.0)
    return home + s * x, ds * x + s * dx, dds * x + 2 * ds * dx + s * ddx


def write_excite_bag(path: Path, mechanism: Mechanism, *, duration: float, rate: float,
                     storage: str = 'mcap', compression: str | None = None) -> int:
    """
    Write the exciting motion's ``/joint_states``, ``duration`` s at ``rate`` Hz.

    Positions, velocities and efforts of the actuated joints: the efforts are the batch
    solve of ``mechanism`` carrying :data:`EXCITE_TRUTH`'s payload, plus its drives'
    friction (Eq. E2) and offsets, plus Gaussian noise of :data:`EFFORT_NOISE` (seeded:
    the same bag every time). Returns the cycles.
    """
    import dataclasses

    from rps_force_monitor.core.leg_dynamics import friction_force
    from rps_force_monitor.params.records import MonitorConfig

    truth = EXCITE_TRUTH
    machine = Mechanism(dataclasses.replace(
        mechanism.config, platform_mass=truth['platform_mass'],
        platform_mass_centre=tuple(truth['platform_mass_centre']),
        platform_inertia=tuple(truth['platform_inertia'])))
    period_ns, times = _ticks(duration, rate)
    home = mechanism.inverse_kinematics(np.array([0.34]), np.zeros(1), np.zeros(1)).lengths[0]
    lengths, rates, accelerations = excite_motion(times, home)
    solved = machine.solve_batch(lengths, None, leg_rates=rates,
                                 leg_accelerations=accelerations).actuator_forces
    deadband = MonitorConfig().friction_velocity_deadband
    efforts = (np.asarray(solved) + friction_force(rates, truth['actuator_friction_coulomb'],
                                                   truth['actuator_friction_viscous'], deadband)
               + np.asarray(truth['actuator_effort_offsets'])
               + np.random.default_rng(25).normal(scale=EFFORT_NOISE, size=lengths.shape))
    with _DemoWriter(path, storage, compression) as out:
        joints = out.connection('/joint_states', _JOINTS)
        for tick in range(len(lengths)):
            stamp = START_NS + tick * period_ns
            out.write(joints, stamp, out.joint_state(stamp, lengths[tick], rates[tick],
                                                     efforts[tick]))
    return len(lengths)
