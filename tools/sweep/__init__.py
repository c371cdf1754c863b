"""Monte Carlo and gain sweeps of the experiment (docs/sweeps.md).

The package is callable, so that ``maglev.sweep(spec, workers=2)`` runs one (maglev.api.sweep)
whatever of maglev.sweep.* has been imported before: the import system binds the subpackage to the
name ``maglev.sweep``, so a plain function of that name would be replaced by it.
"""
import sys
import types


class _CallablePackage(types.ModuleType):
    def __call__(self, spec, workers=None, out=None, **kwargs):
        from maglev.api import sweep
        return sweep(spec, workers=workers, out=out, **kwargs)


sys.modules[__name__].__class__ = _CallablePackage
