"""The package's exception family: one base, one class per way a solve can fail."""


class RpsForceMonitorError(Exception):
    """Base of every error the package raises on purpose."""


class ConfigError(RpsForceMonitorError, ValueError):
    """A parameters file or parameter value that cannot describe a mechanism."""


class MissingParameterError(ConfigError):
    """A required parameter (a dimension of the mechanism) that no source gives."""


class InputError(RpsForceMonitorError, ValueError):
    """An argument of the wrong shape, a non-finite value or an unknown body name."""


class KinematicsError(RpsForceMonitorError):
    """The leg lengths, or the pose asked for, give no usable pose."""


class ForwardKinematicsError(KinematicsError):
    """Newton's method found no pose in the home assembly mode for these lengths."""


class UnreachableLengthsError(ForwardKinematicsError):
    """No assembly of the platform closes with these leg lengths."""


class UnreachablePoseError(ForwardKinematicsError):
    """Forward kinematics at a pose's own leg lengths does not return to that pose."""


class BeyondStrokeError(KinematicsError):
    """A leg length outside ``leg_length_range``: no actuator of the mechanism reaches it."""


class PoseOutOfRangeError(KinematicsError):
    """A pose outside the parametrisation: the tilt must be in [0, 90) deg."""


class BelowBaseError(KinematicsError):
    """A pose with a sphere centre not above the base: not the home assembly mode."""


class SingularPoseError(RpsForceMonitorError):
    """The platform's 6x6 main-pair system is too ill-conditioned to trust."""

    def __init__(self, message: str, condition_number: float) -> None:
        super().__init__(message)
        self.condition_number = condition_number
