"""One exception family for the project; messages name the field and the accepted values."""


class BhtError(Exception):
    """Base of every error this project raises on purpose."""


class ConfigError(BhtError, ValueError):
    """A configuration value (file, preset, command line) is invalid."""


class DynamicsError(BhtError):
    """A dynamics query cannot be answered (e.g. a singular task Jacobian)."""


class SingularJacobianError(DynamicsError):
    """The task Jacobian is singular (or too ill-conditioned) at this configuration."""


class DeviceError(BhtError):
    """A device cannot be opened, or stopped answering (a vendor SDK, a driver's watchdog)."""
