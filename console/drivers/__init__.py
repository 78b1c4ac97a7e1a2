"""Drivers for real haptic masters (docs/devices.md): the vendor SDK behind the Device protocol.

`handle` holds what every Cartesian haptic device shares (frames, units, the master model's
kinematics, force limit, watchdog); `geomagic` (Touch / PHANToM, OpenHaptics through
pyOpenHaptics, extra ``[geomagic]``) and `forcedimension` (omega, sigma, delta, forcedimension-core,
extra ``[forcedimension]``) adapt one SDK each. The SDKs are imported only by the factories.
"""
