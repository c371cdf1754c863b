"""maglev: finite-time disturbance observer + NFTSM control of a PCI-1711 maglev rig (docs/api.md).

    import maglev
    r = maglev.run_experiment(case=1, controllers=("proposed", "nftsmc1"), duration_s=25.0)
    r.metrics["controllers"]["proposed"]["rms_error_m"]

The names of ``__all__`` are the stable surface. Each is imported on first use (module-level
__getattr__), so ``import maglev`` and the command line's light subcommands pay for nothing else.
"""
from __future__ import annotations

import importlib

# name -> the module that defines it
_HOMES = {
    "run_experiment": "maglev.api",
    "ExperimentResult": "maglev.experiment.core",
    "RunAborted": "maglev.experiment.core",
    "sweep": "maglev.api",
    "SweepResult": "maglev.api",
    "open_daq": "maglev.drivers",
    "DaqError": "maglev.drivers",
    "load_rig": "maglev.config",
    "load_gains": "maglev.config",
    "UsageError": "maglev.errors",
    "RigFileError": "maglev.drivers.rig",
    "GainError": "maglev.firmware.params",
}

__all__ = list(_HOMES)


def __getattr__(name):
    if name not in _HOMES:
        raise AttributeError(f"module 'maglev' has no attribute {name!r}")
    value = getattr(importlib.import_module(_HOMES[name]), name)
    globals()[name] = value
    return value


def __dir__():
    return sorted(set(globals()) | set(__all__))
