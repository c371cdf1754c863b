"""The names tools/ imports from the emulated rig's old single module, kept until tools/ imports them
from their modules: maglev.hil.disturbance (DISTURBANCE_ONSET_S), maglev.hil.rig (MaglevRig),
maglev.hil.params (PlantParams). Nothing in hil/, drivers/ or tests/ imports this module.

The rig's parts: card (the PCI-1711 and its conversions), params, disturbance, plant, truth, rig.
"""
from __future__ import annotations

from .disturbance import DISTURBANCE_ONSET_S
from .params import PlantParams
from .rig import MaglevRig

__all__ = ["DISTURBANCE_ONSET_S", "MaglevRig", "PlantParams"]
