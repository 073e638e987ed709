"""Control-design workbench for an active quarter-car suspension with actuator delay.

Implements and checks Yao et al., "Adaptive control of a nonlinear suspension with
time-delay compensation", J. Vibroengineering 21(3), 2019.

The public API: ``import workbench as wb`` gives the nouns and verbs, each loaded on first
use (SPEC 1, through ``lazy_loader``: importing the package costs nothing of sympy, scipy
or casadi)::

    wb.Plant, wb.Controller, wb.ClosedLoop, wb.SimulationSettings   the nouns
    wb.QuarterCarParameters, wb.AdaptiveParameters                   the paper's numbers
    wb.Parameters, wb.Interval                                       a plug-in's numbers
    wb.simulate -> wb.SimulationResult                               one run
    wb.sweep -> xarray.Dataset (wb.SweepSpec, wb.Axis)               many runs
    wb.margins -> wb.Margins, wb.roots -> wb.Roots,                  the loop at rest
    wb.certify -> wb.Certificate
    wb.codegen.write_package                                         the embedded C

Examples
--------
>>> import workbench as wb
>>> result = wb.simulate("adaptive", "bump", settings=wb.SimulationSettings(duration=0.1))
>>> float(round(result.t[-1], 4))
0.0999
"""

import _thread
import time as _time

import lazy_loader as _lazy

__version__ = "0.1.0"
#: When this process imported the package [ns since the epoch]: a source file modified
#: later means the code running may not be the code on disk, and the derived-artefact
#: cache (keyed by the files' contents) is then bypassed
#: (:func:`workbench.core.source_digest.sources_changed`).
_IMPORTED_AT = _time.time_ns()

_lazy_getattr, __dir__, __all__ = _lazy.attach(
    __name__,
    submodules=["codegen"],
    submod_attrs={
        "closed_loop": ["ClosedLoop"],
        "controllers.adaptive": ["AdaptiveParameters"],
        "controllers.controller": ["Controller"],
        "core.params": ["Interval", "Parameters", "SimulationSettings"],
        "lti.loop_analysis": ["Certificate", "Margins", "Roots", "certify", "margins",
                              "roots"],
        "models.plant": ["Plant"],
        "models.quarter_car_declaration": ["QuarterCarParameters"],
        "sim.simulation": ["SimulationResult", "simulate"],
        "explore.sweep": ["Axis", "SweepSpec", "sweep"],
    },
)

#: One first use at a time: threads resolving names at once would import the same
#: modules concurrently, and CPython's import-deadlock avoidance can then hand one of them
#: a half-initialised module (``typing`` without ``ClassVar``, seen under 48 threads).
_RESOLVING = _thread.RLock()


def __getattr__(name: str):
    with _RESOLVING:
        return _lazy_getattr(name)

