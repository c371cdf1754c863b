"""The configuration a run reads: rig files (maglev.config.rigfile, bundled ones in rigs/) and gains
files (maglev.config.gains)."""
from .gains import gains_of, load_gains
from .rigfile import bundled_rigs, load_rig, rig_of

__all__ = ["load_rig", "load_gains", "bundled_rigs", "rig_of", "gains_of"]
