"""Disturbance profiles (the NSS HDD benchmark's w, eta, nu, n)."""

from designer.disturbances.nss import NSS_FLUTTER, Disturbance, DisturbanceGenerator, DisturbanceSpec, FlutterMode

__all__ = ["NSS_FLUTTER", "Disturbance", "DisturbanceGenerator", "DisturbanceSpec", "FlutterMode"]
